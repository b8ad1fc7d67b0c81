//! `rpf bench trainer`: steps per second at batch 64 on real PETS09 crops, fp32
//! and bf16 alternating in one run (issue #19). The figures are printed, not
//! asserted; what is asserted is that each precision asked for was timed.

use crate::common::*;

#[test]
fn both_precisions_are_timed_in_one_run_on_real_crops() {
    let printed = rpf(&["bench", "trainer", "--no-peer", "--repeats", "2", "--json"]);
    let v: serde_json::Value = serde_json::from_str(printed.lines().last().unwrap()).unwrap_or_else(|e| panic!("{e}: {printed}"));
    for k in ["steps_per_s", "steps_per_s_fp32", "steps_per_s_bf16", "memory_update_us_bioslam"] {
        let x = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
        assert!(x > 0.0 && x.is_finite(), "{k} = {x}");
    }
    assert_eq!(v["precision"], "fp32", "the headline figure is the first precision's: {v}");
    assert!(printed.contains("bf16 / fp32"), "{printed}");
}

#[test]
fn an_unknown_precision_is_named_in_the_error() {
    let stderr = rpf_fails(&["bench", "trainer", "--precision", "fp8"]);
    assert!(stderr.contains("fp8") && stderr.contains("bf16"), "{stderr}");
}
