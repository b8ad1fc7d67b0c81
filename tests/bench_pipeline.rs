//! `rpf bench pipeline`: the deployed services flat out with OCL training. Alone in its test binary (test binaries run one after another)
//! so that no lock-step evaluation competes with it for the 2 cores: its
//! figures depend on the frame path keeping up and on the trainer (at nice 10)
//! getting CPU time.

mod common;

use common::*;

#[test]
fn bench_pipeline_reports_every_stage_with_ocl_running() {
    // The bench's default 450 frames per source: with fewer, a loaded host's
    // trainer (nice 10) may not step twice within a run, and steps/s reads 0.
    let printed = rpf(&["bench", "pipeline", "--json"]);
    println!("{printed}");
    let v: serde_json::Value = serde_json::from_str(printed.lines().last().unwrap()).unwrap();
    for k in ["main_hz", "ocl_steps_per_s", "perception_ms", "tracking_ms", "reid_ms", "ocl_step_ms"] {
        let x = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing"));
        assert!(x > 0.0, "{k} = {x}");
    }
    for stage in ["camera", "perception", "tracker", "reid", "trainer"] {
        assert!(v["peak_rss_mib"][stage].as_f64().unwrap() > 5.0, "peak memory of {stage}");
    }
    let sources = v["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 2, "demo video and PETS09");
    assert!(sources[1]["main_hz"].as_f64().unwrap() > 0.0);
}
