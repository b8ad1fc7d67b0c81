//! deploy/install.sh for each recipe, staged under a DESTDIR: every service of
//! the role gets its binary, a systemd unit that restarts it, is ordered after
//! the router and reads environment files that exist, zenoh credentials, and
//! a service config that loads; the router config is the role's.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::bin;

/// `KEY=value` lines of a unit's sections (repeated keys kept in order).
fn unit(path: &Path) -> BTreeMap<String, Vec<String>> {
    let mut keys: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for l in std::fs::read_to_string(path).unwrap().lines() {
        let l = l.trim();
        if l.starts_with('#') || l.starts_with('[') {
            continue;
        }
        if let Some((k, v)) = l.split_once('=') {
            keys.entry(k.to_string()).or_default().push(v.to_string());
        }
    }
    keys
}

fn install(role: &str) -> PathBuf {
    let dest = std::env::temp_dir().join(format!("rpf-deploy-{role}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dest);
    let out = Command::new("bash")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/install.sh"))
        .arg(role)
        .env("DESTDIR", &dest)
        .env("RPF_ROBOT", "rover-7")
        .env("RPF_BIN", bin("rpf").parent().unwrap())
        .output()
        .unwrap();
    assert!(out.status.success(), "install.sh {role}: {}", String::from_utf8_lossy(&out.stderr));
    dest
}

#[test]
fn each_recipe_installs_units_that_restart_their_service_after_the_router() {
    let recipes = [
        ("all-in-one", vec!["camera", "perception", "tracker", "reid", "trainer", "follower"], "robot-router.json5"),
        ("robot", vec!["camera", "perception", "tracker", "reid", "follower"], "robot-router.json5"),
        ("base-station", vec!["trainer"], "base-station-router.json5"),
    ];
    for (role, services, router) in recipes {
        let dest = install(role);
        let units = dest.join("etc/systemd/system");
        let mut installed: Vec<String> = std::fs::read_dir(&units).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        installed.sort();
        let mut expected: Vec<String> = services.iter().map(|s| format!("rpf-{s}.service")).chain(["rpf-router.service".into(), "rpf.target".into()]).collect();
        expected.sort();
        assert_eq!(installed, expected, "{role}: units");
        for s in services.iter().copied().chain(["router"]) {
            let u = unit(&units.join(format!("rpf-{s}.service")));
            let exec = &u["ExecStart"][0];
            let program = exec.split_whitespace().next().unwrap();
            assert!(dest.join(program.trim_start_matches('/')).is_file(), "{role}/{s}: {program} not installed");
            assert_eq!(u["Restart"], ["always"], "{role}/{s}");
            if s == "follower" {
                // Ready and watched (tests/follower_watchdog.rs): a hung follower is restarted.
                assert_eq!((u["Type"].as_slice(), u["NotifyAccess"].as_slice()), (&["notify".to_string()][..], &["main".to_string()][..]), "{role}/{s}");
                assert!(u["WatchdogSec"].first().is_some_and(|w| w.parse::<f64>().is_ok_and(|w| w > 0.0)), "{role}/{s}: {:?}", u["WatchdogSec"]);
            }
            assert_eq!(u["WantedBy"], ["rpf.target"], "{role}/{s}");
            if s != "router" {
                assert!(u["After"][0].contains("rpf-router.service"), "{role}/{s}: ordered after the router");
                for env in &u["EnvironmentFile"] {
                    if !env.starts_with('-') {
                        assert!(dest.join(env.trim_start_matches('/')).is_file(), "{role}/{s}: {env} missing");
                    }
                }
                let creds = std::fs::read_to_string(dest.join(format!("etc/rpf/credentials/{s}.env"))).unwrap();
                assert!(creds.contains(&format!("RPF_ZENOH_USER={s}\n")) && creds.contains("RPF_ZENOH_PASSWORD="), "{role}/{s}: {creds}");
            }
        }
        // The router config is the role's and loads; the service config loads with this host's paths.
        let shipped = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/zenoh").join(router)).unwrap();
        assert_eq!(std::fs::read_to_string(dest.join("etc/rpf/zenoh/router.json5")).unwrap(), shipped, "{role}: router config");
        zenoh::Config::from_file(dest.join("etc/rpf/zenoh/router.json5")).unwrap();
        let toml_path = dest.join("etc/rpf/rpf.toml");
        let reid: rpf_reid::ReidConfig = rpf_runtime::load_section(Some(&toml_path), "reid").unwrap();
        let trainer: rpf_trainer::TrainerConfig = rpf_runtime::load_section(Some(&toml_path), "trainer").unwrap();
        let camera: rpf_camera::config::CameraConfig = rpf_runtime::load_section(Some(&toml_path), "camera").unwrap();
        assert!(reid.weights.starts_with("/usr/local/share/rpf/models/"), "{}", reid.weights);
        assert_eq!((reid.state_dir.as_str(), trainer.state_dir.as_str()), ("/var/lib/rpf/state/reid", "/var/lib/rpf/state/trainer"));
        assert_eq!(camera.source, "/dev/video0");
        assert_eq!(trainer.nice, if role == "base-station" { 0 } else { 10 }, "{role}: the trainer yields the CPU only where it shares it");
        let env = std::fs::read_to_string(dest.join("etc/rpf/rpf.env")).unwrap();
        assert!(env.contains("RPF_ROBOT=rover-7\n"), "{env}");
        let users = std::fs::read_to_string(dest.join("etc/rpf/zenoh-users.txt")).unwrap();
        assert_eq!(users.lines().any(|l| l.starts_with("base-station:")), role == "robot", "{role}: the base station's login is on the robot");
        // Running it again keeps what is there (passwords, edited configs).
        let before = std::fs::read_to_string(dest.join("etc/rpf/zenoh-users.txt")).unwrap();
        let again = Command::new("bash")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/install.sh"))
            .arg(role)
            .env("DESTDIR", &dest)
            .env("RPF_BIN", bin("rpf").parent().unwrap())
            .output()
            .unwrap();
        assert!(again.status.success());
        assert_eq!(std::fs::read_to_string(dest.join("etc/rpf/zenoh-users.txt")).unwrap(), before, "{role}: passwords kept");
        std::fs::remove_dir_all(&dest).ok();
    }
}
