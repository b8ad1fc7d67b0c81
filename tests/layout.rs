//! The workspace's layout (issue #18): the six services are deployables over
//! their own libraries, and none of them depends on another. What two services
//! share lives in `libs/` (the model reid runs and the trainer trains, image
//! helpers, the runtime); the wire format lives in `proto/`. Checked on
//! `cargo metadata`, so a new sideways dependency fails here.

use std::path::Path;

#[test]
fn no_service_depends_on_another_service() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let services_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("services");
    let is_service = |manifest: &str| Path::new(manifest).parent().and_then(Path::parent) == Some(services_dir.as_path());
    let packages = meta["packages"].as_array().unwrap();
    let services: Vec<&str> = packages.iter().filter(|p| is_service(p["manifest_path"].as_str().unwrap())).map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(services.len(), 6, "the six services live in services/: {services:?}");
    let mut sideways = Vec::new();
    for p in packages.iter().filter(|p| is_service(p["manifest_path"].as_str().unwrap())) {
        for d in p["dependencies"].as_array().unwrap() {
            // Tests may pair two services (reid's outbox against the trainer's intake); the code may not.
            let shipped = d["kind"].is_null() || d["kind"] == "build";
            if shipped && services.contains(&d["name"].as_str().unwrap()) {
                sideways.push(format!("{} → {}", p["name"].as_str().unwrap(), d["name"].as_str().unwrap()));
            }
        }
    }
    assert!(sideways.is_empty(), "services depending on services: {sideways:?}");
}
