//! Adds an rpath to the project's libtorch so the training binary and the tests find it.
fn main() {
    mesa_build::link_libtorch_rpath();
}
