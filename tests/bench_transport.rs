//! `rpf bench transport`: PETS09 frames through zenoh on loopback, with zenoh's
//! shared memory on (its default) and off through `--zenoh-cfg`, and the envelope's
//! own encode and decode times beside them (issue #19, "decode once, copy never"),
//! with the subscriber in this process and in a second one.

use crate::common::*;

/// The bench runs both cores flat out and floods loopback with 1.3 MB frames: it takes
/// the heavy-test turn and the kill tests' turn (in that order; nothing takes them the
/// other way round), so that no timing-sensitive test runs beside it.
fn turns() -> (std::sync::MutexGuard<'static, ()>, std::sync::MutexGuard<'static, ()>) {
    let heavy = one_at_a_time();
    (heavy, crate::fault_tolerance::ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner()))
}

fn transport(cfg: &[&str], separate: bool) -> serde_json::Value {
    let mut args = vec!["bench", "transport", "--frames", "30", "--latency-frames", "20", "--repeats", "1", "--json"];
    if separate {
        args.push("--separate-processes");
    }
    for c in cfg {
        args.extend(["--zenoh-cfg", c]);
    }
    let printed = rpf(&args);
    serde_json::from_str(printed.lines().last().unwrap()).unwrap_or_else(|e| panic!("{e}: {printed}"))
}

#[test]
fn raw_and_jpeg_frames_cross_with_and_without_shared_memory_and_between_processes() {
    let _turns = turns();
    for (cfg, separate) in [(&[][..], false), (&["transport/shared_memory/enabled:false"][..], false), (&[][..], true)] {
        let v = transport(cfg, separate);
        assert_eq!(v["zenoh_cfg"], serde_json::json!(cfg), "the zenoh keys the run used are reported");
        assert_eq!(v["separate_processes"], separate);
        assert_eq!(v["raw_frame_bytes"], 768.0 * 576.0 * 3.0, "raw frames are RGB8 768×576");
        for k in ["raw", "jpeg"] {
            for m in ["fps", "latency_ms_p50", "latency_ms_p99", "encode_ms", "decode_ms"] {
                let x = v[format!("{k}_{m}").as_str()].as_f64().unwrap_or_else(|| panic!("{cfg:?}: {k}_{m} missing: {v}"));
                assert!(x > 0.0 && x.is_finite(), "{cfg:?}: {k}_{m} = {x}");
            }
            assert!(v[format!("{k}_latency_ms_p99").as_str()].as_f64() >= v[format!("{k}_latency_ms_p50").as_str()].as_f64());
        }
    }
}

#[test]
fn a_zenoh_key_that_does_not_exist_is_named_in_the_error() {
    let stderr = rpf_fails(&["bench", "transport", "--repeats", "1", "--zenoh-cfg", "transport/no_such_key:1"]);
    assert!(stderr.contains("transport/no_such_key"), "{stderr}");
}
