//! Link libtorch so that test and bench binaries run without LD_LIBRARY_PATH
//! (the same as tch-0.27.0's own build.rs): torch-sys passes the
//! rpath only to its C++ shim, and `--as-needed` would drop libtorch.so (and with it CUDA).
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        if let Some(lib) = std::env::var_os("DEP_TCH_LIBTORCH_LIB") {
            println!("cargo:rustc-link-arg=-Wl,-rpath={}", lib.to_string_lossy());
        }
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-ltorch");
    }
}
