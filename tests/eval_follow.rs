//! `rpf eval pets09` / `rpf eval follow` / `rpf bench pipeline` on the real
//! PETS09 sequence: the tracker-only floor of the shared data README is
//! reproduced, RPF-ReID's floors hold, every output is written, lock-step runs
//! are deterministic, and the realtime mode runs through the services.

use crate::common::*;

#[test]
fn tracker_only_following_reproduces_the_040_floor_on_the_16_pets09_tasks() {
    let _turn = one_at_a_time();
    let (summary, out) = pets09("none", &["--people", "tests/data/pets09_s2l1_people.txt"]);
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
    // Column `k` of a task's row in a tasks.csv.
    let column = |csv: &str, task: &str, k: usize| -> f64 {
        let row = csv.lines().find(|l| l.split(',').nth(1) == Some(task)).unwrap_or_else(|| panic!("task {task} in tasks.csv"));
        row.split(',').nth(k).unwrap().parse().unwrap()
    };
    assert_eq!(frames.lines().count() as u64, s["frames"].as_u64().unwrap());
    assert!(image::open(task.join("confidence.png")).is_ok() && image::open(out.join("success_none.png")).is_ok());

    // Scored by person (`--people`; the ground truth gives a person who comes back into view a new id):
    // a task whose person comes back under a later id has more target frames, the others the same;
    // the tracker alone stays on the id it locked onto, so it follows nobody back.
    let by_person = std::fs::read_to_string(out.join("tasks_by_person.csv")).unwrap();
    assert!(image::open(out.join("success_none_by_person.png")).is_ok());
    for task in ["1", "2", "3", "4", "5", "6", "9", "10", "11", "12", "13", "14", "15", "17", "18", "19"] {
        let (own, person) = (column(&csv, task, 3), column(&by_person, task, 3));
        let returns = ["9", "10", "11", "12", "13", "14", "15", "18", "19"].contains(&task);
        assert!(if returns { person > own } else { person == own }, "task {task}: target frames {own} by id, {person} by person");
    }
    let person_mean = summary["none"]["by_person"]["mean_success_rate"].as_f64().unwrap();
    assert!(person_mean < mean - 0.1, "the tracker alone by person {person_mean}, by id {mean}");

    // --resume keeps the tasks whose results exist and runs the rest: task 1's frames are made to output
    // nothing (a kept task keeps that), task 2's results are deleted (it runs again, as before).
    let success = |csv: &str, task: &str| column(csv, task, 4);
    let blanked: String = frames
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["output"] = serde_json::Value::Null;
            v.to_string() + "\n"
        })
        .collect();
    std::fs::write(task.join("frames.jsonl"), blanked).unwrap();
    std::fs::remove_dir_all(out.join("none/task02")).unwrap();
    let det = shared().join("data/pets09_s2l1/det/det.txt");
    let seq = shared().join("data/pets09_s2l1");
    rpf(&[
        "eval",
        "pets09",
        "--reid",
        "none",
        "--preset",
        "reference",
        "--fps",
        "7",
        "--sequence",
        seq.to_str().unwrap(),
        "--detections",
        det.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
    ]);
    let resumed = std::fs::read_to_string(out.join("tasks.csv")).unwrap();
    assert!(success(&csv, "1") > 0.1, "task 1 succeeds on some frames to begin with");
    assert_eq!(success(&resumed, "1"), 0.0, "task 1 was kept as it was left, not run again");
    assert_eq!(success(&resumed, "2"), success(&csv, "2"), "task 2 ran again");
    assert!(out.join("none/task02/summary.json").is_file());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn lockstep_ocl_runs_are_identical() {
    let _turn = one_at_a_time();
    // Task 9 is present from the first frame; 90 frames of OCL, twice.
    let runs: Vec<serde_json::Value> = (0..2)
        .map(|i| {
            let out = TestDir::new(&format!("rpf-follow-det-{i}"));
            let video = out.join("annotated.mp4");
            let mut args = vec!["--fps", "7", "--max-frames", "90"];
            // The annotated video is an output only: the second run writes it, and must still match the first.
            if i == 1 {
                args.extend(["--video-out", video.to_str().unwrap()]);
            }
            follow_pets09_task9("ocl", &out, &args);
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

    // `--seeds`: one run per trainer seed. Seed 0 is the config's, so its run is the run
    // above to the frame; another seed changes what is learned, so its scores differ.
    let out = TestDir::new("rpf-follow-seeds");
    let printed = follow_pets09_task9("ocl", &out, &["--fps", "7", "--max-frames", "90", "--seeds", "0,3"]);
    assert!(printed.contains("median over 2 trainer seeds"), "{printed}");
    let seeds: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("seeds.json")).unwrap()).unwrap();
    assert_eq!(seeds["seeds"], serde_json::json!([0, 3]));
    let rates: Vec<f64> = seeds["runs"].as_array().unwrap().iter().map(|r| r["success_rate"].as_f64().unwrap()).collect();
    assert_eq!(seeds["median_success_rate"].as_f64().unwrap(), (rates[0] + rates[1]) / 2.0);
    assert_eq!(rates[0], runs[0]["success_rate"].as_f64().unwrap());
    let seed_frames = |seed: u64| std::fs::read_to_string(out.join(format!("seed-{seed}/frames.jsonl"))).unwrap();
    assert_eq!(seed_frames(0), runs[0]["frames_jsonl"].as_str().unwrap(), "seed 0 is the config's seed: the same run");
    assert_ne!(seed_frames(3), seed_frames(0), "another trainer seed learned the same to every score");
    // `rpf eval pets09 --seeds`: the table once per seed, into seed-N. Its task 9 at seed 3 is
    // the run above to the frame (the seed reaches the trainer the same way), and seeds.json
    // holds that seed's means and their median.
    let table = TestDir::new("rpf-pets09-seeds");
    let seq = shared().join("data/pets09_s2l1");
    let det = seq.join("det/det.txt");
    let printed = rpf(&[
        "eval",
        "pets09",
        "--reid",
        "ocl",
        "--tasks",
        "9",
        "--fps",
        "7",
        "--max-frames",
        "90",
        "--sequence",
        seq.to_str().unwrap(),
        "--detections",
        det.to_str().unwrap(),
        "--people",
        "tests/data/pets09_s2l1_people.txt",
        "--seeds",
        "3",
        "--out",
        table.to_str().unwrap(),
    ]);
    assert!(printed.contains("median over 1 trainer seeds") && printed.contains("by person:"), "{printed}");
    assert_eq!(std::fs::read_to_string(table.join("seed-3/ocl/task09/frames.jsonl")).unwrap(), seed_frames(3), "pets09 --seeds 3 is follow's seed 3");
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(table.join("seeds.json")).unwrap()).unwrap();
    assert_eq!(t["runs"][0]["means"]["mean_success_rate"].as_f64().unwrap(), rates[1]);
    assert_eq!(t["median_success_rate"].as_f64().unwrap(), rates[1]);
    assert!(t["by_person"]["median_success_rate"].as_f64().is_some(), "{t}");
    let refused = rpf_fails(&["eval", "pets09", "--reid", "fixed", "--seeds", "0,1", "--out", table.to_str().unwrap()]);
    assert!(refused.contains("--seeds: only --reid ocl learns"), "{refused}");
    std::fs::remove_dir_all(&table).ok();
    std::fs::remove_dir_all(&out).ok();
    // Once trainer weights are in use, frames carry the pretrained anchor's score per track.
    let anchored = runs[0]["frames_jsonl"]
        .as_str()
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["decision"]["weights_version"].as_u64().unwrap_or(0) > 0)
        .filter(|v| v["decision"]["tracks"].as_array().is_some_and(|t| t.iter().any(|t| t["anchor"].as_f64().is_some_and(|a| (-1.0..=2.0).contains(&a)))))
        .count();
    assert!(anchored >= 10, "frames with anchor scores after the first weights: {anchored}");
}

#[test]
fn ocl_evaluation_gives_the_accuracy_matrix_and_learning_beats_the_fixed_extractor() {
    let _turn = one_at_a_time();
    let out = TestDir::new("rpf-eval-ocl");
    let seq = shared().join("data/pets09_s2l1");
    let printed = rpf(&[
        "eval",
        "ocl",
        "--sequence",
        seq.to_str().unwrap(),
        "--target-id",
        "9",
        "--every",
        "6",
        "--memory",
        "reservoir,none,fixed",
        "--out",
        out.to_str().unwrap(),
    ]);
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
    let _turn = one_at_a_time();
    let (summary, out) = pets09("fixed", &[]);
    assert_eq!(summary["fixed"]["tasks"], 16);
    let (success, wrong) = means(&summary, "fixed");
    // Shared detections, reference preset, rpf's rule. With the skin-colour orientation: 0.527 / 0.149;
    // with the pose-only orientation (issue #15): 0.513 success, 0.182 wrong target;
    // with `lock_on_split` (task 3's split box not learned from): 0.523 / 0.172.
    assert!(success >= 0.49, "mean success {success}");
    assert!(wrong <= 0.20, "mean wrong-target rate {wrong}");
    coasted_boxes_are_predictions_in_plain_view(&out.join("fixed"));
    std::fs::remove_dir_all(&out).ok();
}

/// Coasting (`[reid] coast_frames`, README "Coasting through a detector's miss"),
/// read from every task's frames: each coasted box belongs to a target id missing
/// from the frame's tracks, lies inside the image, is covered by no track beyond
/// the overlap guard, and most land on the label. Measured on the 16 tasks (shared
/// detections, fixed extractor, by id): 109 coasted frames, 40 of the 49 with a
/// label within 50 px of it (the others continue an output already on someone else).
fn coasted_boxes_are_predictions_in_plain_view(dir: &std::path::Path) {
    let (mut coasted, mut labelled, mut on_label) = (0, 0, 0);
    for task in std::fs::read_dir(dir).unwrap() {
        let frames = std::fs::read_to_string(task.unwrap().path().join("frames.jsonl")).unwrap();
        for r in frames.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()) {
            if !r["decision"]["reason"].as_str().is_some_and(|s| s.contains("coasted")) {
                continue;
            }
            coasted += 1;
            let b: rpf_proto::BBox = serde_json::from_value(r["output"].clone()).unwrap();
            let tracks = r["decision"]["tracks"].as_array().unwrap();
            assert!(tracks.iter().all(|t| t["id"] != r["output_track"]), "frame {}: the coasted id is among the tracks", r["frame"]);
            assert!(b.x > 0.0 && b.y > 0.0 && b.x + b.w < 768.0 && b.y + b.h < 576.0, "frame {}: coasted box {b:?} at the border", r["frame"]);
            for t in tracks {
                let o: rpf_proto::BBox = serde_json::from_value(t["bbox"].clone()).unwrap();
                let covered = rpf_reid::track_evidence::covered_share(&b, &o);
                assert!(covered <= 0.2, "frame {}: coasted box {b:?} covered {covered:.2} by track {}", r["frame"], t["id"]);
            }
            if let Ok(g) = serde_json::from_value::<rpf_proto::BBox>(r["gt"].clone()) {
                labelled += 1;
                on_label += usize::from(rpf_evaluation::following_metrics::is_success(Some(&b), Some(&g)));
            }
        }
    }
    assert!(coasted >= 40, "coasted frames: {coasted}");
    assert!(on_label as f64 >= 0.7 * labelled as f64, "coasted boxes on the label: {on_label} of {labelled}");
}

#[test]
fn a_chosen_box_that_held_two_people_goes_to_the_one_it_was_chosen_on() {
    let _turn = one_at_a_time();
    // PETS09 task 3, rpf's detector: the labelled first box picks track 30, whose box covers the
    // target and the woman behind him; seven frames later track 31 is born on the target and 30
    // stays on the woman. Without `lock_on_split` every method followed her (0.139 / 0.730, the
    // fixed extractor; README, "A chosen box that held two people"). With it, the two are judged
    // against the chosen box once apart, and track 31 is the target (measured 0.903 / 0.004).
    let off = std::env::temp_dir().join(format!("rpf-lock-on-split-off-{}.toml", std::process::id()));
    let config = std::fs::read_to_string("configs/rpf.toml").unwrap();
    assert!(config.contains("\nlock_on_split = true "), "configs/rpf.toml sets lock_on_split");
    std::fs::write(&off, config.replace("\nlock_on_split = true ", "\nlock_on_split = false ")).unwrap();
    let (summary, out) = pets09_on(None, "fixed", &["--tasks", "3", "--config", off.to_str().unwrap()]);
    let (without, without_wrong) = means(&summary, "fixed");
    std::fs::remove_dir_all(&out).ok();
    std::fs::remove_file(&off).ok();
    let (summary, out) = pets09_on(None, "fixed", &["--tasks", "3"]);
    let (with, with_wrong) = means(&summary, "fixed");
    assert!(without < 0.3 && without_wrong > 0.5, "without the split rule the woman is followed: {without} / {without_wrong}");
    assert!(with >= 0.85 && with_wrong <= 0.02, "with it: {with} / {with_wrong}");
    let frames = std::fs::read_to_string(out.join("fixed/task03/frames.jsonl")).unwrap();
    let reasons: Vec<String> = frames
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter_map(|r| r["decision"]["reason"].as_str().map(str::to_string))
        .collect();
    let pending = reasons.iter().filter(|r| r.contains("appeared on the target's box")).count();
    assert!((3..=20).contains(&pending), "frames judged before the decision: {pending}");
    assert!(reasons.iter().any(|r| r.contains("like the chosen box over 5 frames apart") && r.contains("is the target")), "no decision written");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn ocl_floor_and_margin_over_the_fixed_extractor_on_pets09_tasks() {
    let _turn = one_at_a_time();
    // Two short tasks (220 and 185 target frames): the whole 16-task OCL table
    // takes about 40 minutes here, too long for every CI run; it is a command
    // (`rpf eval pets09 --reid ocl`) and its figures are in the README.
    let (summary, out) = pets09("fixed,ocl", &["--tasks", "5,6"]);
    let (ocl, ocl_wrong) = means(&summary, "ocl");
    let (fixed, fixed_wrong) = means(&summary, "fixed");
    // Paper rule (earlier session): ocl 0.657 success / 0.025 wrong target, fixed 0.634 / 0.132.
    // rpf's rule with the skin-colour orientation: ocl 0.714 / 0.000, fixed 0.465 / 0.000;
    // with the pose-only track orientation (issue #15): ocl 0.798 / 0.000, fixed 0.501 / 0.000.
    // With the pretrained anchor (issue #14, on by default): ocl 0.793 / 0.000 (task 5 0.841, task 6 0.746).
    assert!(ocl >= 0.68, "ocl mean success {ocl}");
    assert!(ocl_wrong <= 0.02, "ocl mean wrong-target rate {ocl_wrong}");
    // The goal: the online learning earns its place — more success, no more wrong-target frames.
    assert!(ocl >= fixed + 0.05 && ocl_wrong <= fixed_wrong, "ocl {ocl} / {ocl_wrong} against fixed {fixed} / {fixed_wrong}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn the_paper_rule_is_kept_exactly_and_rpfs_rule_beats_it_with_the_fixed_extractor() {
    let _turn = one_at_a_time();
    // Shared detections, fixed extractor: the paper's Algorithm 1 is deterministic and
    // keeps its figures (0.470 / 0.163 before rpf's rule existed, with the skin-colour
    // orientation; 0.4815 / 0.1911 with the pose-only orientation of issue #15 and flag-0
    // ground-truth frames ignored), and rpf's rule is better in both success and wrong-target rate.
    let (paper, out) = pets09("fixed", &["--rule", "paper"]);
    let (ps, pw) = means(&paper, "fixed");
    assert!((ps - 0.4815).abs() < 0.0005 && (pw - 0.1911).abs() < 0.0005, "paper rule: {ps} / {pw}");
    std::fs::remove_dir_all(&out).ok();
    let (rpf_rule, out) = pets09("fixed", &["--rule", "rpf"]);
    let (rs, rw) = means(&rpf_rule, "fixed");
    assert!(rs > ps + 0.03 && rw < pw, "rpf rule {rs} / {rw} against the paper's {ps} / {pw}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn cached_and_uncached_runs_give_the_same_frames_and_every_decision_is_written() {
    let _turn = one_at_a_time();
    // 120 frames of task 9 with the fixed extractor: once reading the sequence
    // cache (perception, tracks, pretrained features), once computing everything.
    let cache = TestDir::new("rpf-seqcache-test");
    let run = |extra: &[&str], tag: &str| -> Vec<serde_json::Value> {
        let out = TestDir::new(&format!("rpf-follow-cache-{tag}"));
        let args = [&["--fps", "7", "--max-frames", "120"], extra].concat();
        let printed = follow_pets09_task9("fixed", &out, &args);
        assert!(printed.contains("failed frames: id switch"), "eval follow prints the failure causes: {printed}");
        let frames = std::fs::read_to_string(out.join("frames.jsonl")).unwrap();
        std::fs::remove_dir_all(&out).ok();
        frames.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
    };
    let computed = run(&["--no-cache"], "computed");
    // --max-frames 120 of 795: too short to leave a cache, so build one with a whole run first.
    let out = TestDir::new("rpf-follow-cache-build");
    follow_pets09_task9("none", &out, &["--fps", "7", "--cache-dir", cache.to_str().unwrap()]);
    std::fs::remove_dir_all(&out).ok();
    assert!(std::fs::read_dir(&cache).unwrap().count() == 1, "a whole run leaves one cache file");
    let cached = run(&["--cache-dir", cache.to_str().unwrap()], "cached");
    std::fs::remove_dir_all(&cache).ok();
    assert_eq!(computed.len(), cached.len());
    for (a, b) in computed.iter().zip(&cached) {
        assert_eq!(a["output_track"], b["output_track"], "frame {}", a["frame"]);
        assert_eq!(a["state"], b["state"], "frame {}", a["frame"]);
        let (ca, cb) = (a["confidence"].as_f64().unwrap(), b["confidence"].as_f64().unwrap());
        assert!((ca - cb).abs() < 1e-4, "frame {}: confidence {ca} vs {cb}", a["frame"]);
    }
    // Every frame says how it was decided: the rule, the memory, every track's scores.
    let tracking = computed
        .iter()
        .find(|r| r["state"] == "tracking" && r["decision"]["reason"].as_str().unwrap().contains("> δ_sw"))
        .expect("a frame tracked above δ_sw, saying so");
    let d = &tracking["decision"];
    assert!(d["memory"]["targets"].as_u64().unwrap() > 0 && d["memory"]["others"].as_u64().unwrap() > 0, "{d}");
    let tracks = d["tracks"].as_array().unwrap();
    assert!(!tracks.is_empty() && tracks.iter().all(|t| t["parts"].as_array().unwrap().len() == 10 && t["bbox"].is_object()), "{d}");
    assert!(tracks.iter().any(|t| t["parts"].as_array().unwrap().iter().any(|p| p.is_number())), "some part is scored: {d}");
}

/// `rpf eval follow --reid REID` on the demo video with its labels (printed):
/// `summary.json` and the output directory.
fn follow_demo(reid: &str) -> (serde_json::Value, TestDir) {
    let labels = repo().join("tests/data/demo_zed_following_labels.txt");
    let video = shared().join("data/demo/zed_following.mp4");
    let out = TestDir::new(&format!("rpf-follow-demo-{reid}"));
    let printed =
        rpf(&["eval", "follow", "--source", video.to_str().unwrap(), "--labels", labels.to_str().unwrap(), "--reid", reid, "--out", out.to_str().unwrap()]);
    println!("{printed}");
    let s = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (s, out)
}

#[test]
fn the_demo_labels_cover_the_video_and_lock_step_follows_on_them() {
    let _turn = one_at_a_time();
    // tests/data/demo_zed_following_labels.txt, made by eye (see its .md): every frame of the
    // 312-frame demo video, the target visible in 206.
    let labels = repo().join("tests/data/demo_zed_following_labels.txt");
    let text = std::fs::read_to_string(&labels).unwrap();
    assert_eq!(text.lines().count(), 312);
    let present = text.lines().filter(|l| !l.ends_with(" 0 0 0 0")).count();
    assert_eq!(present, 206);
    let (s, out) = follow_demo("fixed");
    assert_eq!(s["target_frames"], 206);
    // Fixed extractor, rpf rule, lock-step: 0.597 success, 0.128 wrong target with the skin-colour
    // orientation; 0.578 / 0.535 with the pose-only one (README, demo table; occluders are
    // learned as "other" only once trainer weights are in use, so not here).
    let success = s["success_rate"].as_f64().unwrap();
    assert!(success >= 0.55, "demo success {success}");
    std::fs::remove_dir_all(&out).ok();
}

/// Whether a lock-step frame's output is within 50 px of its label's centre
/// (`None` where there is no output or no labelled target).
fn output_on_the_label(r: &serde_json::Value) -> Option<bool> {
    let centre = |b: &serde_json::Value| {
        let f = |k: &str| b[k].as_f64().unwrap();
        (f("x") + f("w") / 2.0, f("y") + f("h") / 2.0)
    };
    let (o, g) = (r["output"].is_object().then(|| centre(&r["output"]))?, r["gt"].is_object().then(|| centre(&r["gt"]))?);
    Some((g.0 - o.0).hypot(g.1 - o.1) <= 50.0)
}

/// Frames of a lock-step `frames.jsonl` that were learned from while the
/// output was not the labelled target (the labelled target absent, or the
/// output's centre more than 50 px from its label's): the samples that teach
/// the online learning the wrong person.
fn frames_learned_from_the_wrong_person(frames: &[serde_json::Value]) -> usize {
    frames
        .iter()
        .filter(|r| r["decision"]["learned"] == true && r["state"] == "tracking" && r["output"].is_object())
        .filter(|r| output_on_the_label(r) != Some(true))
        .count()
}

#[test]
fn on_the_demo_the_online_learning_is_not_taught_the_look_alike() {
    let _turn = one_at_a_time();
    // Issue #14: two men in dark tops and olive shorts cross and stand one in front of
    // the other; ByteTrack hands the hidden target's id to the man in front. Before the
    // occluder in front of the target was learned as "other" the online learning was
    // taught the wrong man on 118 frames and OCL scored 0.617 success / 0.481 wrong
    // target; with it: 6 frames, 0.660 / 0.074 (README, "Occluders as negatives").
    let (s, out) = follow_demo("ocl");
    let frames: Vec<serde_json::Value> = std::fs::read_to_string(out.join("frames.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let occluder_frames = frames.iter().filter(|r| r["decision"]["reason"].as_str().unwrap().contains("in front of it learned as other")).count();
    assert!(occluder_frames > 0, "the man in front of the target is learned as other on some frame");
    let wrong_learned = frames_learned_from_the_wrong_person(&frames);
    assert!(wrong_learned <= 20, "learned from the wrong person on {wrong_learned} frames");
    // ByteTrack's id stays on the jacket man after the crossings at frames 127 and 217 and
    // scores 0.4-0.6 there, while the target under another id scores above δ_reid: the id
    // is handed over to the target (`[reid] handover`), on each of those frames onto the
    // labelled target (README, "Handing a doubtful target over").
    let handovers: Vec<&serde_json::Value> = frames.iter().filter(|r| r["decision"]["reason"].as_str().unwrap().contains("handed over")).collect();
    assert!(!handovers.is_empty(), "no handover on the demo");
    for r in &handovers {
        assert_eq!(output_on_the_label(r), Some(true), "frame {}: handed over to someone else: {}", r["frame"], r["decision"]["reason"]);
    }
    // The target comes back at frames 198 and 282 on a new track scoring 0.89-0.94 while
    // nobody else scores above δ_sw: it is clearly the target and is taken after two
    // frames instead of ζ_reid = 5 (`[reid] clear_candidate_frames`), each time on the
    // labelled target (README, "A candidate that is clearly the target").
    let clear: Vec<&serde_json::Value> = frames.iter().filter(|r| r["decision"]["reason"].as_str().unwrap().contains("clearly the target")).collect();
    assert!(!clear.is_empty(), "no clear candidate on the demo");
    for r in &clear {
        assert_eq!(output_on_the_label(r), Some(true), "frame {}: a clear candidate that is someone else: {}", r["frame"], r["decision"]["reason"]);
    }
    let (success, wrong) = (s["success_rate"].as_f64().unwrap(), s["wrong_target_rate"].as_f64().unwrap());
    assert!(success >= 0.65 && wrong <= 0.10, "demo OCL {success} / {wrong}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn track_orientation_at_the_labelled_crops_in_the_sequence() {
    let _turn = one_at_a_time();
    // Issue #15: front/back from the pose alone, read by the tracks where the crops were cut from.
    let out = TestDir::new("rpf-orientation");
    let seq = shared().join("data/pets09_s2l1");
    let printed = rpf(&["eval", "orientation", "--sequence", seq.to_str().unwrap(), "--preset", "reference", "--fps", "7", "--out", out.to_str().unwrap()]);
    println!("{printed}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("orientation.json")).unwrap()).unwrap();
    let all = r["all"]["track_accuracy"].as_f64().unwrap();
    assert!(r["all"]["tracked"].as_u64().unwrap() >= 100, "{}", r["all"]);
    // Measured 0.943 (99 of 105 tracked labels; the design set 0.917, the held-out 0.880, the group set 1.000).
    assert!(all >= 0.93, "track orientation accuracy {all}");
    // No group of people worse than the mean by more than the labelling noise (0.10), where it has ≥ 10 crops.
    for (group, g) in r["by_group"].as_object().unwrap() {
        let (n, acc) = (g["tracked"].as_u64().unwrap(), g["track_accuracy"].as_f64().unwrap());
        if n >= 10 && !group.ends_with('?') {
            assert!(acc >= all - 0.10, "{group}: {acc:.3} over {n} against the mean {all:.3}");
        }
    }
    assert!(r["by_group"]["front skin dark"]["tracked"].as_u64().unwrap() >= 10);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
#[ignore = "slow tier (about 90 minutes on 2 cores): scripts/test.sh --slow"]
fn slow_ocl_beats_the_fixed_extractor_on_the_16_pets09_tasks_with_rpfs_detector() {
    // Issue #14's goal on the whole table: the online learning at least 0.05 more successful
    // than the fixed extractor, with no more wrong-target frames. rpf's own detector,
    // reference preset, 7 fps, rpf's rule, scored by person (`--people`: PETS09's ground
    // truth gives a person who comes back into view a new id, and by id alone following
    // them back is a wrong target; README, "The same person under several ids"). By id
    // (printed, not asserted) OCL has more wrong-target frames than fixed: 0.260 against 0.172.
    let _turn = one_at_a_time();
    let (summary, out) = pets09_on(None, "fixed,ocl", &["--people", "tests/data/pets09_s2l1_people.txt"]);
    assert_eq!(summary["ocl"]["tasks"], 16);
    let by_person = |method: &str| {
        let m = &summary[method]["by_person"];
        (m["mean_success_rate"].as_f64().unwrap(), m["mean_wrong_target_rate"].as_f64().unwrap())
    };
    let (ocl, ocl_wrong) = by_person("ocl");
    let (fixed, fixed_wrong) = by_person("fixed");
    assert!(ocl >= fixed + 0.05 && ocl_wrong <= fixed_wrong, "by person: ocl {ocl:.3} / {ocl_wrong:.3} against fixed {fixed:.3} / {fixed_wrong:.3}");
    std::fs::remove_dir_all(&out).ok();
}
