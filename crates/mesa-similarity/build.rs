//! Adds an rpath to the project's libtorch so tests and benches find it.
fn main() {
    mesa_build::link_libtorch_rpath();
}
