//! `rpf doctor`: checks, in one place, everything rpf loads at run time.

use std::path::PathBuf;
use std::process::ExitCode;

use serde::Serialize;

#[derive(Debug, Clone, clap::Args)]
pub struct DoctorArgs {
    /// Folder with the model files.
    #[arg(long, default_value = "../shared/models")]
    pub models: PathBuf,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The model files rpf's defaults use.
const MODELS: [&str; 5] = [
    "yolox_nano_416x416.onnx",
    "blazepose_landmark_full_world.onnx",
    "osnet_x0_25_market1501.safetensors",
    "osnet_x0_25_market1501.onnx",
    "osnet_x0_25_market1501_featuremap.onnx",
];

#[derive(Debug, Serialize)]
struct Check {
    name: String,
    ok: bool,
    detail: String,
}

fn check(name: &str, r: Result<String, String>) -> Check {
    match r {
        Ok(detail) => Check { name: name.into(), ok: true, detail },
        Err(detail) => Check { name: name.into(), ok: false, detail },
    }
}

fn tool_version(tool: &str) -> Result<String, String> {
    let out = std::process::Command::new(tool).arg("-version").output().map_err(|e| format!("{tool}: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(text.lines().next().unwrap_or_default().to_string())
}

pub fn run(args: DoctorArgs) -> anyhow::Result<ExitCode> {
    let mut checks = vec![
        check("onnxruntime", rpf_engines::init_onnx_runtime().map(|i| i.dylib.display().to_string()).map_err(|e| e.to_string())),
        check(
            "onnx-model",
            rpf_engines::onnx::load_session(&args.models.join("yolox_nano_416x416.onnx"), 1)
                .map(|s| format!("yolox_nano: inputs {:?}", s.inputs().iter().map(|i| i.name().to_string()).collect::<Vec<_>>()))
                .map_err(|e| e.to_string()),
        ),
        check(
            "libtorch",
            rpf_engines::torch::probe()
                .map(|t| format!("device {}, cuda {} ({} devices), {} cpu threads", t.device, t.cuda_available, t.cuda_devices, t.cpu_threads))
                .map_err(|e| e.to_string()),
        ),
        check("ffmpeg", tool_version("ffmpeg")),
        check("ffprobe", tool_version("ffprobe")),
    ];
    for m in MODELS {
        let p = args.models.join(m);
        checks.push(check(
            &format!("model {m}"),
            std::fs::metadata(&p).map(|md| format!("{} ({} bytes)", p.display(), md.len())).map_err(|e| format!("{}: {e}", p.display())),
        ));
    }
    let ok = checks.iter().all(|c| c.ok);
    if args.json {
        println!("{}", serde_json::json!({ "ok": ok, "checks": checks }));
    } else {
        for c in &checks {
            println!("{} {:<44} {}", if c.ok { "ok  " } else { "FAIL" }, c.name, c.detail);
        }
    }
    Ok(if ok { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
