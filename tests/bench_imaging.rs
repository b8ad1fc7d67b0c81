//! `rpf bench imaging`: the frame path's resamplers on real PETS09 frames and boxes,
//! each against its plain per-pixel form (issue #19). The figures are printed, not
//! asserted; what is asserted is that every fast output equals the plain one to the bit.

use crate::common::*;

#[test]
fn the_fast_resamplers_give_the_plain_ones_output_on_real_frames() {
    let printed = rpf(&["bench", "imaging", "--frames", "3", "--json"]);
    let v: serde_json::Value = serde_json::from_str(printed.lines().last().unwrap()).unwrap_or_else(|e| panic!("{e}: {printed}"));
    for (stage, at_least) in [("letterbox", 3), ("keypoint_square", 3), ("reid_patch", 3)] {
        let calls = v[stage]["calls"].as_u64().unwrap_or_else(|| panic!("{stage}: no calls: {v}"));
        assert!(calls >= at_least, "{stage}: {calls} calls");
        assert_eq!(v[stage]["identical"].as_u64(), Some(calls), "{stage}: every output equals the plain form's: {v}");
        for k in ["fast_ms", "plain_ms", "ratio"] {
            let x = v[stage][k].as_f64().unwrap_or_else(|| panic!("{stage}.{k} missing: {v}"));
            assert!(x > 0.0 && x.is_finite(), "{stage}.{k} = {x}");
        }
    }
}

#[test]
fn a_sequence_folder_without_ground_truth_is_named_in_the_error() {
    let stderr = rpf_fails(&["bench", "imaging", "--mot", "/nonexistent/seq"]);
    assert!(stderr.contains("/nonexistent/seq/gt/gt.txt"), "{stderr}");
}
