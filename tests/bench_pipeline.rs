//! `rpf bench pipeline`: the deployed services flat out with OCL training. Alone in its test binary (test binaries run one after another)
//! so that no lock-step evaluation competes with it for the 2 cores: its
//! figures depend on the frame path keeping up and on the trainer (at nice 10)
//! getting CPU time.

use crate::common::*;

#[test]
fn bench_pipeline_reports_every_stage_with_ocl_running() {
    // The bench's default 450 frames per source. On the demo video the frame path
    // (perception with BlazePose full on every person) takes both cores flat out, and
    // the trainer (nice 10) may not step twice in its 35 s: that is a figure, not a failure.
    let printed = rpf(&["bench", "pipeline", "--json"]);
    println!("{printed}");
    let v: serde_json::Value = serde_json::from_str(printed.lines().last().unwrap()).unwrap();
    let sources = v["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 2, "demo video and PETS09");
    for s in sources {
        let name = s["source"].as_str().unwrap();
        // The frame path ran and each stage reported its time.
        for k in ["main_hz", "perception_ms", "tracking_ms", "reid_ms"] {
            let x = s[k].as_f64().unwrap_or_else(|| panic!("{name}: {k} missing"));
            assert!(x > 0.0, "{name}: {k} = {x}");
        }
        // Each stage's p99 is reported beside its median, and is not below it.
        for k in ["perception_ms", "tracking_ms", "reid_ms"] {
            let (p50, p99) = (s[k].as_f64().unwrap(), s[format!("{k}_p99").as_str()].as_f64().unwrap_or_else(|| panic!("{name}: {k}_p99 missing")));
            assert!(p99 >= p50, "{name}: {k} p99 {p99} below its median {p50}");
        }
        // Frames lost per stage, of the camera's frames: perception keeps the newest and
        // skips the rest while it is busy; every stage after it answers what it was given
        // (the main path's rate is what reid answered).
        let published = s["frames_published"].as_u64().unwrap();
        let dropped = &s["dropped"];
        let perception = dropped["perception"].as_u64().unwrap_or_else(|| panic!("{name}: dropped.perception missing"));
        assert!(published > 0 && perception < published, "{name}: perception dropped {perception} of {published}");
        let answered = s["target_states"].as_u64().unwrap();
        let lost_after = dropped["tracker"].as_u64().unwrap() + dropped["reid"].as_u64().unwrap();
        assert!(answered + perception + lost_after >= published, "{name}: {answered} answered + {perception} + {lost_after} dropped < {published} published");
        // Steps/s is a figure, reported for each source (0 when the trainer, at nice 10 behind a
        // frame path that takes both cores, did not step twice in the run).
        assert!(s["ocl_steps_per_s"].as_f64().is_some_and(|x| x >= 0.0), "{name}: ocl_steps_per_s");
        for stage in ["camera", "perception", "tracker", "reid", "trainer"] {
            assert!(s["peak_rss_mib"][stage].as_f64().unwrap() > 5.0, "{name}: peak memory of {stage}");
        }
    }
    // With OCL running, learning happens in the deployed pipeline: the trainer stepped and its
    // weights reached reid (the version reid reports) in at least one of the two runs.
    let stepped = sources.iter().filter(|s| s["weights_version"].as_u64().unwrap_or(0) > 0 && s["ocl_step_ms"].as_f64().is_some()).count();
    assert!(stepped >= 1, "the trainer's weights reached reid in neither run");
    assert_eq!(v["with_trainer"], true);
}
