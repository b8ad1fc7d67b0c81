use std::path::PathBuf;

fn main() {
    // Bake the resolved ONNX Runtime library path in, so binaries need no environment.
    println!("cargo:rerun-if-env-changed=RPF_ORT_LIB_DIR");
    let dir = std::env::var_os("RPF_ORT_LIB_DIR").map(PathBuf::from).expect("RPF_ORT_LIB_DIR is not set: run scripts/setup.sh");
    let lib = dir.join("libonnxruntime.so.1.31.1");
    let lib = lib.canonicalize().unwrap_or_else(|e| panic!("{} not found ({e}): run scripts/setup.sh", lib.display()));
    println!("cargo:rustc-env=RPF_ORT_DYLIB={}", lib.display());
    rpf_linkage::link_libtorch();
}
