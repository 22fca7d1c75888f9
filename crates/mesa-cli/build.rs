//! Adds an rpath to the project's libtorch (for the `torch` feature's XFeat commands).
fn main() {
    mesa_build::link_libtorch_rpath();
}
