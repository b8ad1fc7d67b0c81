//! The shipped configs: every service section parses to exactly the paper's
//! defaults the code holds, and every zenoh config keeps multicast scouting off.

use std::path::Path;

fn shipped() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/rpf.toml")).unwrap()
}

fn section<T: serde::de::DeserializeOwned + Default>(name: &str) -> T {
    rpf_runtime::config::parse_section(&shipped(), "configs/rpf.toml", name).unwrap()
}

#[test]
fn the_service_config_is_the_defaults() {
    assert_eq!(section::<rpf_camera::CameraConfig>("camera"), Default::default());
    assert_eq!(section::<rpf_perception::PerceptionConfig>("perception"), Default::default());
    assert_eq!(section::<rpf_tracker::TrackerConfig>("tracker"), Default::default());
    assert_eq!(section::<rpf_reid::ReidConfig>("reid"), Default::default());
    assert_eq!(section::<rpf_trainer::TrainerConfig>("trainer"), Default::default());
    assert_eq!(section::<rpf_follower::FollowerConfig>("follower"), Default::default());
    let reid: rpf_reid::ReidConfig = section("reid");
    let trainer: rpf_trainer::TrainerConfig = section("trainer");
    // The paper's defaults (docs/architecture.md §3).
    assert_eq!((reid.delta_sw, reid.delta_reid, reid.zeta_reid, reid.ridge_lambda), (0.35, 0.7, 5, 1.0));
    assert_eq!((trainer.short_term_size, trainer.long_term_size, trainer.batch_size, trainer.delta_l), (64, 512, 64, 0.02));
}

fn json5_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            json5_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "json5") {
            out.push(p);
        }
    }
}

#[test]
fn every_shipped_zenoh_config_has_multicast_scouting_off() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    json5_files(&root.join("configs"), &mut files);
    json5_files(&root.join("deploy"), &mut files);
    assert!(files.len() >= 2, "{files:?}");
    for f in files {
        let c = zenoh::Config::from_file(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false", "{}", f.display());
    }
    let default = zenoh::Config::from_json5(rpf_proto::session::DEFAULT_CLIENT_CONFIG).unwrap();
    assert_eq!(default.get_json("scouting/multicast/enabled").unwrap(), "false");
}
