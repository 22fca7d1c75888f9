//! Adds an rpath to the project's libtorch so tests, benches and the training binary find it.
fn main() {
    mesa_build::link_libtorch_rpath();
}
