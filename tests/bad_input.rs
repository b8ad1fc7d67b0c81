//! Bad input fails early with a message that names what is wrong.

use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;

fn run_camera(args: &[&str]) -> (bool, String, Duration) {
    let t0 = Instant::now();
    let out = Command::new(bin("rpf-camera")).args(["--connect", &free_endpoint()]).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned(), t0.elapsed())
}

#[test]
fn an_unreadable_source_fails_at_start_naming_it() {
    let not_video = format!("{}/configs/rpf.toml", env!("CARGO_MANIFEST_DIR"));
    let empty_dir = TestDir::new("rpf-empty");
    for (source, why) in [
        ("/no/such/video.mp4", "No such file"),
        (not_video.as_str(), "not a readable video"),
        ("/dev/video97", "camera device not available"),
        (empty_dir.to_str().unwrap(), "no .jpg"),
    ] {
        let (ok, stderr, took) = run_camera(&["--source", source]);
        assert!(!ok, "{source} should fail");
        assert!(stderr.contains(source) && stderr.contains(why), "{source}: {stderr}");
        assert!(took < Duration::from_secs(10), "{source} took {took:?} to fail");
    }
}

#[test]
fn a_config_typo_names_file_section_and_key() {
    let path = std::env::temp_dir().join(format!("rpf-typo-{}.toml", std::process::id()));
    std::fs::write(&path, "[camera]\nsorce = \"x.mp4\"\n").unwrap();
    let (ok, stderr, _) = run_camera(&["--config", path.to_str().unwrap()]);
    assert!(!ok);
    assert!(stderr.contains(path.to_str().unwrap()) && stderr.contains("[camera]") && stderr.contains("sorce"), "{stderr}");
}

#[test]
fn a_trainer_with_an_unknown_memory_strategy_or_stage_says_which() {
    let path = std::env::temp_dir().join(format!("rpf-trainer-bad-{}.toml", std::process::id()));
    std::fs::write(&path, "[trainer]\ntrainable_from = \"conv9\"\n").unwrap();
    let state = TestDir::new("rpf-trainer-bad-state");
    let run = |extra: &[&str]| {
        Command::new(bin("rpf-trainer"))
            .args(["--connect", &free_endpoint(), "--state-dir"])
            .arg(&state)
            .args(extra)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap()
    };
    let out = run(&["--memory", "fifo"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("'fifo'") && err.contains("--memory") && err.contains("reservoir"), "{err}");
    let out = run(&["--config", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("conv9") && err.contains("conv3"), "{err}");
    // The same strategy in the config file: the file, the section, the value and what is allowed.
    std::fs::write(&path, "[trainer]\nmemory = \"fifo\"\n").unwrap();
    let out = run(&["--config", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(path.to_str().unwrap()) && err.contains("[trainer]") && err.contains("fifo") && err.contains("reservoir"), "{err}");
    std::fs::remove_file(&path).ok();
    std::fs::remove_dir_all(&state).ok();
}
