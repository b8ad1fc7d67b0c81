//! The binaries run with an empty environment: ONNX Runtime and libtorch are
//! found through paths baked in at build time, not through variables.

use std::process::Command;

#[test]
fn doctor_passes_with_no_environment() {
    let models = crate::common::shared().join("models");
    let out = Command::new(crate::common::bin("rpf"))
        .env_clear()
        .env("PATH", "/usr/local/bin:/usr/bin:/bin")
        .args(["--log", "warn", "doctor", "--json", "--models", models.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap_or("{}")).unwrap();
    assert!(out.status.success() && v["ok"] == true, "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    let torch = v["checks"].as_array().unwrap().iter().find(|c| c["name"] == "libtorch").unwrap();
    println!("libtorch: {}", torch["detail"]);
}
