//! deploy/install.sh for each recipe, staged under a DESTDIR: every service of
//! the role gets its binary, a systemd unit that restarts it, is ordered after
//! the router and reads environment files that exist, zenoh credentials, and
//! a service config that loads; the router config is the role's. Every unit
//! runs as a user of its own with nothing writable but its state directory,
//! systemd hands each secret to its one service, no secret is readable by
//! anyone else, and `systemd-analyze` rates every unit "OK" or better.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{bin, TestDir};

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

fn install(role: &str) -> TestDir {
    let dest = TestDir::new(&format!("rpf-deploy-{role}"));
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
        assert_eq!((reid.state_dir.as_str(), trainer.state_dir.as_str()), ("/var/lib/rpf-reid", "/var/lib/rpf-trainer"));
        for (s, state_dir) in [("reid", &reid.state_dir), ("trainer", &trainer.state_dir)] {
            if services.contains(&s) {
                // The one directory the unit may write is the one the service keeps its state in.
                let u = unit(&units.join(format!("rpf-{s}.service")));
                assert_eq!(format!("/var/lib/{}", u["StateDirectory"][0]), *state_dir, "{role}/{s}");
            }
        }
        // Weights are signed on the trainer's host with a key that never leaves it, and checked by reid.
        let keys = dest.join("etc/rpf/keys");
        let (private, public) = (keys.join("weights-signing.pem"), keys.join("weights-verify.pem"));
        if services.contains(&"trainer") {
            let u = unit(&units.join("rpf-trainer.service"));
            assert_eq!(u["LoadCredential"], ["weights-signing.pem:/etc/rpf/keys/weights-signing.pem"], "{role}");
            assert_eq!(trainer.weights_signing_key, "/run/credentials/rpf-trainer.service/weights-signing.pem", "{role}");
            let signer = rpf_proto::weights_signature::WeightsSigner::from_pem_file(&private).unwrap();
            let verifier = rpf_proto::weights_signature::WeightsVerifier::from_pem_file(&public).unwrap();
            assert_eq!(signer.key_id(), verifier.key_id(), "{role}: the two halves of one key");
        } else {
            assert!(!private.exists(), "{role}: the trainer's private key is not on a host without a trainer");
            assert_eq!(trainer.weights_signing_key, "", "{role}");
        }
        if services.contains(&"reid") {
            assert_eq!(reid.weights_verify_key, "/etc/rpf/keys/weights-verify.pem", "{role}");
        }
        // Every credential the router's config names is one its unit loads.
        let router_unit = unit(&units.join("rpf-router.service"));
        let loaded: Vec<&str> = router_unit["LoadCredential"].iter().map(|c| c.split(':').next().unwrap()).collect();
        for path in shipped.split('"').filter(|p| p.starts_with("/run/credentials/")) {
            let id = path.strip_prefix("/run/credentials/rpf-router.service/").unwrap_or_else(|| panic!("{role}: {path} is not the router's credential"));
            assert!(loaded.iter().any(|l| *l == id || id.starts_with(&format!("{l}_"))), "{role}: {id} is not loaded by rpf-router.service ({loaded:?})");
        }
        // No secret is readable by anyone but root (systemd reads them for their service).
        use std::os::unix::fs::PermissionsExt;
        let public_files = ["rpf.toml", "rpf.env", "zenoh/router.json5", "zenoh/client.json5", "keys/weights-verify.pem"];
        let etc = dest.join("etc/rpf");
        let mut stack = vec![etc.clone()];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).unwrap() {
                let path = e.unwrap().path();
                let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
                let rel = path.strip_prefix(&etc).unwrap().display().to_string();
                if path.is_dir() {
                    stack.push(path);
                } else if !public_files.contains(&rel.as_str()) {
                    assert_eq!(mode & 0o077, 0, "{role}: /etc/rpf/{rel} is a secret but has mode {mode:o}");
                }
            }
        }
        if role == "base-station" {
            let env = std::fs::read_to_string(etc.join("router.env")).unwrap();
            assert!(env.starts_with("RPF_ZENOH_USER=base-station\n"), "{env}");
        }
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

/// `systemd-analyze security --offline=yes` on every shipped unit: each is
/// rated "OK" or better (exposure ≤ 4.9 of 10; deploy/README.md "Units" has the
/// scores), and `systemd-analyze verify` finds no unknown or malformed setting.
#[test]
fn every_unit_is_rated_ok_or_better_by_systemd_analyze_and_verifies() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/systemd");
    let mut units: Vec<PathBuf> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "service")).collect();
    units.sort();
    assert_eq!(units.len(), 7, "the router and six services: {units:?}");
    let analyze = |args: &[&std::ffi::OsStr]| {
        Command::new("systemd-analyze").args(args).output().expect("systemd-analyze (Debian's systemd; scripts/test.sh installs it)")
    };
    for u in &units {
        let out = analyze(&["security".as_ref(), "--offline=yes".as_ref(), u.as_os_str()]);
        let text = String::from_utf8_lossy(&out.stdout);
        let overall = text
            .lines()
            .find(|l| l.contains("Overall exposure level"))
            .unwrap_or_else(|| panic!("{}: {text}{}", u.display(), String::from_utf8_lossy(&out.stderr)));
        // "→ Overall exposure level for rpf-reid.service: 1.4 OK 🙂"
        let mut rating = overall.rsplit(": ").next().unwrap().split_whitespace();
        let (score, label) = (rating.next().unwrap().parse::<f64>().unwrap(), rating.next().unwrap().to_string());
        println!("{}: {score} {label}", u.file_name().unwrap().to_string_lossy());
        assert!(["OK", "SAFE", "PERFECT"].contains(&label.as_str()) && score <= 4.9, "{}: exposure {score} {label}\n{text}", u.display());

        let out = analyze(&["verify".as_ref(), u.as_os_str()]);
        let complaints: Vec<String> = String::from_utf8_lossy(&out.stderr)
            .lines()
            .chain(String::from_utf8_lossy(&out.stdout).lines())
            // The binaries are installed by install.sh, not on the test machine.
            .filter(|l| {
                let not_installed = l.contains("Command /usr/local/bin/rpf") && l.contains("is not executable");
                !(l.trim().is_empty() || not_installed)
            })
            .map(str::to_string)
            .collect();
        assert!(complaints.is_empty(), "{}: {complaints:#?}", u.display());
    }
}
