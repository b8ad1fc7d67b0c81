//! The paper's Table III on this machine: the deployed services (router,
//! camera, perception, tracker, reid, trainer as processes) on a recorded
//! source offered faster than the main path can take it, with OCL training
//! concurrently. Per stage: median ms per message (each service's own
//! processing time), peak resident memory (VmHWM of its process); the main
//! path's rate is `TargetState`s per second out of reid; the trainer's steps/s
//! come from its status, and ms per OCL step is their inverse (it steps back
//! to back while it has samples). Also per stage: p99 ms per message (does it
//! hold under load, or oscillate) and the frames it was given and published
//! nothing for.

use std::process::ExitCode;
use std::time::Duration;

use crate::realtime::{self, RunRecord, RunSpec};

#[derive(Debug, Clone, clap::Args)]
pub struct PipelineBenchArgs {
    #[arg(long, default_value = "../shared/data/demo/zed_following.mp4")]
    pub video: String,
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub mot: String,
    /// Frames per source (the video loops if it is shorter).
    #[arg(long, default_value_t = 450)]
    pub frames: u64,
    /// Rate the camera offers frames at (above what the main path can take, so it runs flat out).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Without the trainer (the main path alone), for comparison.
    #[arg(long)]
    pub no_trainer: bool,
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: std::path::PathBuf,
    #[arg(long)]
    pub json: bool,
}

fn figures(source: &str, r: &RunRecord, offered: u64) -> serde_json::Value {
    let ms = |s: &str| r.stats.get(s).map_or(f64::NAN, |st| st.processing_ms_p50);
    let p99 = |s: &str| r.stats.get(s).map_or(f64::NAN, |st| st.processing_ms_p99);
    let mib = |s: &str| r.peak_rss_kib.get(s).map_or(f64::NAN, |k| *k as f64 / 1024.0);
    let steps = r.ocl_steps_per_s();
    let published = r.camera_frames();
    serde_json::json!({
        "source": source,
        "frames_offered": offered,
        "target_states": r.targets.len(),
        "main_hz": r.target_hz(),
        "perception_ms": ms("perception"),
        "tracking_ms": ms("tracker"),
        "reid_ms": ms("reid"),
        "perception_ms_p99": p99("perception"),
        "tracking_ms_p99": p99("tracker"),
        "reid_ms_p99": p99("reid"),
        // Of the frames the camera published: the main path runs flat out, so
        // perception's are the frames it could not take (it keeps the newest).
        "frames_published": published,
        "dropped": r.stage_drops(published),
        "ocl_steps_per_s": steps,
        "ocl_step_ms": if steps > 0.0 { 1e3 / steps } else { f64::NAN },
        "weights_version": r.targets.values().map(|t| t.weights_version).max().unwrap_or(0),
        "peak_rss_mib": {
            "camera": mib("camera"), "perception": mib("perception"), "tracker": mib("tracker"),
            "reid": mib("reid"), "trainer": mib("trainer"),
        },
    })
}

/// "p50/p99" of a stage's `<key>` and `<key>_p99` figures.
fn p50_p99(r: &serde_json::Value, key: &str, decimals: usize) -> String {
    let v = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    format!("{:.*}/{:.*}", decimals, v(key), decimals, v(&format!("{key}_p99")))
}

pub async fn run(a: PipelineBenchArgs) -> anyhow::Result<ExitCode> {
    let mut rows = Vec::new();
    for source in [&a.video, &a.mot] {
        let mut services: Vec<String> = ["perception", "tracker", "reid"].map(String::from).to_vec();
        let state = std::env::temp_dir().join(format!("rpf-bench-pipeline-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(state.join("reid"));
        let mut extra = vec![format!("reid=--state-dir {}", shlex::try_quote(&state.join("reid").display().to_string())?)];
        if !a.no_trainer {
            services.push("trainer".into());
            let _ = std::fs::remove_dir_all(state.join("trainer"));
            extra.push(format!("trainer=--state-dir {}", shlex::try_quote(&state.join("trainer").display().to_string())?));
        }
        let spec = RunSpec {
            robot: format!("bench{}", std::process::id()),
            router: super::free_tcp_endpoint()?,
            config: a.config.clone(),
            services,
            extra,
            camera: ["--source", source, "--pace", "realtime", "--loop", "--fps", &a.fps.to_string(), "--max-frames", &a.frames.to_string()]
                .map(String::from)
                .to_vec(),
            log: "warn".into(),
            monitor_every: None,
            record: None,
        };
        eprintln!("pipeline on {source}: {} frames offered at {} fps", a.frames, a.fps);
        let record = realtime::run(&spec, Duration::from_secs(10)).await?;
        anyhow::ensure!(record.missing.is_empty(), "could not run: {}", record.missing.join(", "));
        std::fs::remove_dir_all(&state).ok();
        rows.push(figures(source, &record, a.frames));
    }
    println!(
        "{:<44} {:>8} {:>17} {:>15} {:>14} {:>9} {:>9} {:>26} {:>22}",
        "source",
        "main Hz",
        "percept ms p50/99",
        "track ms p50/99",
        "reid ms p50/99",
        "OCL st/s",
        "OCL ms",
        "peak MiB perc/trk/reid/trn",
        "dropped perc/trk/reid"
    );
    for r in &rows {
        let m = &r["peak_rss_mib"];
        let d = &r["dropped"];
        println!(
            "{:<44} {:>8.1} {:>17} {:>15} {:>14} {:>9.2} {:>9.0} {:>26} {:>22}",
            r["source"].as_str().unwrap_or(""),
            r["main_hz"].as_f64().unwrap_or(f64::NAN),
            p50_p99(r, "perception_ms", 1),
            p50_p99(r, "tracking_ms", 2),
            p50_p99(r, "reid_ms", 1),
            r["ocl_steps_per_s"].as_f64().unwrap_or(f64::NAN),
            r["ocl_step_ms"].as_f64().unwrap_or(f64::NAN),
            format!(
                "{:.0}/{:.0}/{:.0}/{:.0}",
                m["perception"].as_f64().unwrap_or(f64::NAN),
                m["tracker"].as_f64().unwrap_or(f64::NAN),
                m["reid"].as_f64().unwrap_or(f64::NAN),
                m["trainer"].as_f64().unwrap_or(f64::NAN)
            ),
            format!("{}/{}/{} of {}", d["perception"], d["tracker"], d["reid"], r["frames_published"]),
        );
    }
    if a.json {
        // The demo video's figures at the top level; both sources under "sources".
        let mut top = rows[0].as_object().cloned().unwrap_or_default();
        top.insert("with_trainer".into(), (!a.no_trainer).into());
        top.insert("sources".into(), serde_json::Value::Array(rows));
        println!("{}", serde_json::Value::Object(top));
    }
    Ok(ExitCode::SUCCESS)
}
