//! Embeds libpython's directory as an rpath so binaries load the interpreter they were built
//! against (pyenv's 3.11.7) rather than the first `libpython3.11.so` the loader finds (Debian's
//! 3.11.2). The directory is also exported (`links = "vla_sim_python"`) so that crates with
//! binaries, which do not depend on pyo3 themselves, can add the same rpath in their build script.
fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
    let cfg = pyo3_build_config::get();
    if let Some(dir) = cfg.lib_dir() {
        println!("cargo:libdir={dir}");
    }
}
