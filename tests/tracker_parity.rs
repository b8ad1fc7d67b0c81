//! Trackers and MOT metrics against published reference outputs and figures.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use crate::common::*;

fn rpf(args: &[&str]) -> String {
    let out = Command::new(bin("rpf")).args(["--log", "warn"]).args(args).output().unwrap();
    assert!(out.status.success(), "rpf {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn track(det: &Path, fps: &str, tracker: &str, preset: &str) -> String {
    rpf(&["track", "--det", det.to_str().unwrap(), "--fps", fps, "--tracker", tracker, "--preset", preset, "--out", "-"])
}

fn eval(gt: &Path, res_text: &str, name: &str) -> serde_json::Value {
    let res = std::env::temp_dir().join(format!("rpf-res-{}-{name}.txt", std::process::id()));
    std::fs::write(&res, res_text).unwrap();
    let out = rpf(&["eval", "mot", "--gt", gt.to_str().unwrap(), "--res", res.to_str().unwrap(), "--json"]);
    serde_json::from_str(out.trim()).unwrap()
}

fn rows(text: &str) -> HashMap<(u32, i64), [f64; 4]> {
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
            ((f[0] as u32, f[1] as i64), [f[2], f[3], f[4], f[5]])
        })
        .collect()
}

#[test]
fn bytetrack_reference_preset_reproduces_the_reference_output() {
    let data = shared().join("data");
    let ours = rows(&track(&data.join("pets09_s2l1/det/det.txt"), "7", "bytetrack", "reference"));
    let reference = rows(&std::fs::read_to_string(data.join("reference/bytetrack_ref_pets09_s2l1.txt")).unwrap());
    let same = reference.iter().filter(|(k, b)| ours.get(k).is_some_and(|o| o.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() <= 0.01 + 1e-9))).count();
    let agreement = same as f64 / reference.len().max(ours.len()) as f64;
    println!("ByteTrack parity: {same} of {} reference rows identical (ours {} rows): {:.4}", reference.len(), ours.len(), agreement);
    assert!(agreement >= 0.995, "agreement {agreement:.4}");
}

#[test]
fn mot_metrics_match_py_motmetrics() {
    let data = shared().join("data");
    let reference = std::fs::read_to_string(data.join("reference/bytetrack_ref_pets09_s2l1.txt")).unwrap();
    let m = eval(&data.join("pets09_s2l1/gt/gt.txt"), &reference, "pets");
    println!("PETS09 reference ByteTrack: {m}");
    assert!((m["mota"].as_f64().unwrap() - 0.6336).abs() < 5e-5, "{m}");
    assert!((m["idf1"].as_f64().unwrap() - 0.4415).abs() < 5e-5, "{m}");
    assert_eq!(m["idsw"], 83, "{m}");
    let tud = data.join("tud/TUD-Campus");
    let test = std::fs::read_to_string(tud.join("tracker_test/test.txt")).unwrap();
    let m = eval(&tud.join("gt/gt.txt"), &test, "tud");
    println!("TUD-Campus py-motmetrics test output: {m}");
    assert!((m["mota"].as_f64().unwrap() - 0.5265).abs() < 5e-5, "{m}");
    assert!((m["idf1"].as_f64().unwrap() - 0.5577).abs() < 5e-5, "{m}");
}

#[test]
fn sort_and_ocsort_on_pets09_and_tud_stay_above_their_floors() {
    let data = shared().join("data");
    let seqs = [
        ("PETS09-S2L1", data.join("pets09_s2l1"), "7"),
        ("TUD-Campus", data.join("tud/TUD-Campus"), "25"),
        ("TUD-Stadtmitte", data.join("tud/TUD-Stadtmitte"), "25"),
    ];
    // Floors: the first honest measurement (README, "Trackers"), less 0.02.
    let floors: HashMap<(&str, &str), (f64, f64)> = HashMap::from([
        (("sort", "PETS09-S2L1"), FLOOR_SORT_PETS),
        (("sort", "TUD-Campus"), FLOOR_SORT_CAMPUS),
        (("sort", "TUD-Stadtmitte"), FLOOR_SORT_STADT),
        (("ocsort", "PETS09-S2L1"), FLOOR_OCSORT_PETS),
        (("ocsort", "TUD-Campus"), FLOOR_OCSORT_CAMPUS),
        (("ocsort", "TUD-Stadtmitte"), FLOOR_OCSORT_STADT),
        (("bytetrack", "PETS09-S2L1"), FLOOR_BYTE_PETS),
        (("bytetrack", "TUD-Campus"), FLOOR_BYTE_CAMPUS),
        (("bytetrack", "TUD-Stadtmitte"), FLOOR_BYTE_STADT),
    ]);
    for tracker in ["bytetrack", "sort", "ocsort"] {
        for (name, dir, fps) in &seqs {
            let res = track(&dir.join("det/det.txt"), fps, tracker, "reference");
            let m = eval(&dir.join("gt/gt.txt"), &res, &format!("{tracker}-{name}"));
            let (mota, idf1) = (m["mota"].as_f64().unwrap(), m["idf1"].as_f64().unwrap());
            println!("{tracker:<10} {name:<15} MOTA {mota:.4} IDF1 {idf1:.4} IDSW {}", m["idsw"]);
            let (fm, fi) = floors[&(tracker, *name)];
            assert!(mota >= fm && idf1 >= fi, "{tracker} on {name}: MOTA {mota:.4} (floor {fm}), IDF1 {idf1:.4} (floor {fi})");
        }
    }
}

#[test]
fn a_malformed_detection_file_names_file_and_line() {
    let path = std::env::temp_dir().join(format!("rpf-bad-det-{}.txt", std::process::id()));
    std::fs::write(&path, "1,-1,10,10,20,40,0.9,-1,-1,-1\n2,-1,10,ten,20,40,0.9,-1,-1,-1\n").unwrap();
    let out = Command::new(bin("rpf")).args(["track", "--det", path.to_str().unwrap(), "--out", "-"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{}:2:", path.display())) && err.contains("\"ten\""), "{err}");
}

// First honest measurement (`rpf track` + `rpf eval mot`, reference preset, see
// README "Trackers") less 0.02, as (MOTA, IDF1).
const FLOOR_SORT_PETS: (f64, f64) = (0.59, 0.33);
const FLOOR_SORT_CAMPUS: (f64, f64) = (0.60, 0.58);
const FLOOR_SORT_STADT: (f64, f64) = (0.69, 0.71);
const FLOOR_OCSORT_PETS: (f64, f64) = (0.55, 0.44);
const FLOOR_OCSORT_CAMPUS: (f64, f64) = (0.56, 0.67);
const FLOOR_OCSORT_STADT: (f64, f64) = (0.67, 0.71);
const FLOOR_BYTE_PETS: (f64, f64) = (0.61, 0.42);
const FLOOR_BYTE_CAMPUS: (f64, f64) = (0.57, 0.65);
const FLOOR_BYTE_STADT: (f64, f64) = (0.67, 0.69);
