//! The fuzz binary links libtorch: an rpath to the project's copy (as the main crates' tests).
fn main() {
    mesa_build::link_libtorch_rpath();
}
