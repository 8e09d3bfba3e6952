//! Adds libpython's directory (exported by the `sim` crate's build script) as an rpath of the
//! binaries, so `vla` and `train` run without LD_LIBRARY_PATH and load the right libpython.
fn main() {
    if let Ok(dir) = std::env::var("DEP_VLA_SIM_PYTHON_LIBDIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
