//! Adds an rpath to the project's libtorch so tests and benches run without LD_LIBRARY_PATH.
fn main() {
    mesa_build::link_libtorch_rpath();
}
