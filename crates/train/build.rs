//! Embeds libpython's location as an rpath so binaries load the interpreter they were built
//! against (pyenv's 3.11.7) instead of whatever `libpython3.11.so` the loader finds first.
fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
}
