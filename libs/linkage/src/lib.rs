//! Build-script helper shared by every package whose binaries or tests link libtorch.
//!
//! tch's own build script adds the link search path, but its link flags do not
//! reach other crates' binaries. Without an rpath the binaries only run with
//! `LD_LIBRARY_PATH` set, and without `--no-as-needed -ltorch` the linker drops
//! libtorch (and with it libtorch_cuda) so CUDA is never detected.

use std::path::PathBuf;

/// Emits the rpath and link flags for libtorch found at `$LIBTORCH/lib`
/// (`.cargo/config.toml` points `LIBTORCH` at the venv's torch package).
pub fn link_libtorch() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let Some(libtorch) = std::env::var_os("LIBTORCH") else {
        panic!("LIBTORCH is not set: run scripts/setup.sh (it makes .rpf/torch, which .cargo/config.toml points LIBTORCH at)");
    };
    let lib = PathBuf::from(libtorch).join("lib");
    let lib = lib.canonicalize().unwrap_or_else(|e| panic!("libtorch lib dir {} not found ({e}): run scripts/setup.sh", lib.display()));
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    println!("cargo:rustc-link-arg=-L{}", lib.display());
    println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
    println!("cargo:rustc-link-arg=-ltorch");
    println!("cargo:rustc-link-arg=-Wl,--as-needed");
}
