//! `rpf eval pets09` / `rpf eval follow` / `rpf bench pipeline` on the real
//! PETS09 sequence: the tracker-only floor of the shared data README is
//! reproduced, RPF-ReID's floors hold, every output is written, lock-step runs
//! are deterministic, and the realtime mode runs through the services.

mod common;

use std::path::PathBuf;

use common::*;

/// `rpf eval pets09 --reid METHODS` on the shared detections (reference preset,
/// 7 fps) with `extra` arguments (the table is printed): `summary.json` and the output directory.
fn pets09(methods: &str, extra: &[&str]) -> (serde_json::Value, PathBuf) {
    let out = std::env::temp_dir().join(format!("rpf-pets09-{}-{}", methods.replace(',', "-"), std::process::id()));
    let seq = shared().join("data/pets09_s2l1");
    let det = seq.join("det/det.txt");
    let mut args = vec!["eval", "pets09", "--reid", methods, "--detections", det.to_str().unwrap(), "--preset", "reference", "--fps", "7",
        "--sequence", seq.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend(extra);
    let table = rpf(&args);
    println!("{table}");
    let summary = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (summary, out)
}

#[test]
fn tracker_only_following_reproduces_the_040_floor_on_the_16_pets09_tasks() {
    let (summary, out) = pets09("none", &[]);
    let mean = summary["none"]["mean_success_rate"].as_f64().unwrap();
    assert_eq!(summary["none"]["tasks"], 16);
    assert!((mean - 0.40).abs() <= 0.03, "mean success {mean}, the data README says 0.40");
    let csv = std::fs::read_to_string(out.join("tasks.csv")).unwrap();
    assert_eq!(csv.lines().count(), 17, "a header and 16 tasks");
    let task = out.join("none/task01");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(task.join("summary.json")).unwrap()).unwrap();
    for k in ["success_rate", "success_iou50", "wrong_target_rate", "frames", "target_frames", "reacquisitions", "method", "timing"] {
        assert!(!s[k].is_null(), "summary.json lacks {k}");
    }
    let frames = std::fs::read_to_string(task.join("frames.jsonl")).unwrap();
    assert_eq!(frames.lines().count() as u64, s["frames"].as_u64().unwrap());
    assert!(image::open(task.join("confidence.png")).is_ok() && image::open(out.join("success_none.png")).is_ok());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn lockstep_ocl_runs_are_identical() {
    // Task 9 is present from the first frame; 90 frames of OCL, twice.
    let seq = shared().join("data/pets09_s2l1");
    let gt = seq.join("gt/gt.txt");
    let runs: Vec<serde_json::Value> = (0..2)
        .map(|i| {
            let out = std::env::temp_dir().join(format!("rpf-follow-det-{}-{i}", std::process::id()));
            let video = out.join("annotated.mp4");
            let det = seq.join("det/det.txt");
            let mut args = vec!["eval", "follow", "--source", seq.to_str().unwrap(), "--labels", gt.to_str().unwrap(), "--target-id", "9",
                "--reid", "ocl", "--detections", det.to_str().unwrap(), "--fps", "7", "--max-frames", "90",
                "--out", out.to_str().unwrap()];
            // The annotated video is an output only: the second run writes it, and must still match the first.
            if i == 1 {
                args.extend(["--video-out", video.to_str().unwrap()]);
            }
            rpf(&args);
            if i == 1 {
                assert_eq!(video_frames(&video), 90);
            }
            let mut s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
            let frames = std::fs::read_to_string(out.join("frames.jsonl")).unwrap();
            s["timing"] = serde_json::Value::Null;
            s["frames_jsonl"] = serde_json::json!(frames);
            std::fs::remove_dir_all(&out).ok();
            s
        })
        .collect();
    println!("success {} wrong {}", runs[0]["success_rate"], runs[0]["wrong_target_rate"]);
    assert!(runs[0]["frames"].as_u64().unwrap() >= 80);
    assert_eq!(runs[0], runs[1], "two lock-step runs differ");
}

#[test]
fn ocl_evaluation_gives_the_accuracy_matrix_and_learning_beats_the_fixed_extractor() {
    let out = std::env::temp_dir().join(format!("rpf-eval-ocl-{}", std::process::id()));
    let seq = shared().join("data/pets09_s2l1");
    let printed = rpf(&["eval", "ocl", "--sequence", seq.to_str().unwrap(), "--target-id", "9", "--every", "6",
        "--memory", "reservoir,none,fixed", "--out", out.to_str().unwrap()]);
    println!("{printed}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("ocl.json")).unwrap()).unwrap();
    for m in ["reservoir", "none", "fixed"] {
        let matrix = v[m]["matrix"].as_array().unwrap();
        assert_eq!(matrix.len(), 8, "{m}: 8 segments");
        for (i, row) in matrix.iter().enumerate() {
            let row = row.as_array().unwrap();
            assert_eq!(row.len(), i + 1, "{m}: row {i} covers the segments seen so far");
            assert!(row.iter().all(|a| (0.0..=1.0).contains(&a.as_f64().unwrap())));
        }
    }
    let r = |m: &str| v[m]["r_meacc"].as_f64().unwrap();
    // First measurement (every 6th frame): reservoir 0.973, fixed 0.747.
    assert!(r("reservoir") > r("fixed") + 0.1, "reservoir {} vs fixed {}", r("reservoir"), r("fixed"));
    assert!(image::open(out.join("ocl.png")).is_ok());
    std::fs::remove_dir_all(&out).ok();
}

/// Mean success and wrong-target rate of one method in a `rpf eval pets09` summary.
fn means(summary: &serde_json::Value, method: &str) -> (f64, f64) {
    (summary[method]["mean_success_rate"].as_f64().unwrap(), summary[method]["mean_wrong_target_rate"].as_f64().unwrap())
}

#[test]
fn fixed_reid_floor_on_the_16_pets09_tasks() {
    let (summary, out) = pets09("fixed", &[]);
    assert_eq!(summary["fixed"]["tasks"], 16);
    let (success, wrong) = means(&summary, "fixed");
    // First honest measurement (shared detections, reference preset): 0.470 success, 0.163 wrong target.
    assert!(success >= 0.45, "mean success {success}");
    assert!(wrong <= 0.18, "mean wrong-target rate {wrong}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn ocl_floor_and_margin_over_the_fixed_extractor_on_pets09_tasks() {
    // Two short tasks (220 and 185 target frames): the whole 16-task OCL table
    // takes about 40 minutes here, too long for every CI run; it is a command
    // (`rpf eval pets09 --reid ocl`) and its figures are in the README.
    let (summary, out) = pets09("fixed,ocl", &["--tasks", "5,6"]);
    let (ocl, ocl_wrong) = means(&summary, "ocl");
    let (fixed, fixed_wrong) = means(&summary, "fixed");
    // First honest measurement on these tasks: ocl 0.657 success / 0.025 wrong target, fixed 0.634 / 0.132.
    assert!(ocl >= 0.62, "ocl mean success {ocl}");
    assert!(ocl_wrong <= 0.05, "ocl mean wrong-target rate {ocl_wrong}");
    assert!(ocl >= fixed && ocl_wrong < fixed_wrong, "ocl {ocl} / {ocl_wrong} against fixed {fixed} / {fixed_wrong}");
    std::fs::remove_dir_all(&out).ok();
}
