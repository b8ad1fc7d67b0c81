//! Perception on the real shared data: detection recall/precision on PETS09
//! against ground truth, and keypoint-derived parts and orientation against
//! crops labelled by hand (`tests/data/pets09_crop_labels.csv`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rpf_perception::{Perception, PerceptionConfig, PersonBox, RgbImage, YoloxDetector};
use rpf_proto::Orientation;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn shared() -> PathBuf {
    let p = std::env::var_os("RPF_SHARED").map(PathBuf::from).unwrap_or_else(|| root().join("../shared"));
    assert!(p.join("models").is_dir(), "shared models not found at {}", p.display());
    p
}

fn config() -> PerceptionConfig {
    let models = shared().join("models");
    PerceptionConfig {
        detector_model: models.join("yolox_nano_416x416.onnx").display().to_string(),
        keypoint_model: models.join("blazepose_landmark_lite.onnx").display().to_string(),
        ..PerceptionConfig::default()
    }
}

fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let iw = (a[0] + a[2]).min(b[0] + b[2]) - a[0].max(b[0]);
    let ih = (a[1] + a[3]).min(b[1] + b[3]) - a[1].max(b[1]);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let i = iw * ih;
    i / (a[2] * a[3] + b[2] * b[3] - i)
}

/// Greedy one-to-one matches at IoU ≥ 0.5, highest IoU first.
fn greedy_matches(gt: &[[f32; 4]], det: &[[f32; 4]]) -> usize {
    let mut pairs: Vec<(f32, usize, usize)> =
        gt.iter().enumerate().flat_map(|(i, g)| det.iter().enumerate().map(move |(j, d)| (iou(*g, *d), i, j))).collect();
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut ug, mut ud) = (vec![false; gt.len()], vec![false; det.len()]);
    let mut n = 0;
    for (v, i, j) in pairs {
        if v < 0.5 {
            break;
        }
        if !ug[i] && !ud[j] {
            ug[i] = true;
            ud[j] = true;
            n += 1;
        }
    }
    n
}

#[test]
fn detector_reproduces_the_reference_recall_and_precision_on_pets09() {
    let data = shared().join("data/pets09_s2l1");
    let mut p = Perception::load(&config()).unwrap();
    let gt = rpf_motchallenge::read_mot_file(&data.join("gt/gt.txt")).unwrap();
    let mut gt_by_frame: BTreeMap<u32, Vec<[f32; 4]>> = BTreeMap::new();
    for r in gt.iter().filter(|r| r.score == 1.0) {
        gt_by_frame.entry(r.frame).or_default().push([r.x as f32, r.y as f32, r.w as f32, r.h as f32]);
    }
    let mut dets: BTreeMap<u32, Vec<PersonBox>> = BTreeMap::new();
    for f in 1..=795u32 {
        let img = RgbImage::open(&data.join(format!("img1/{f:06}.jpg"))).unwrap();
        dets.insert(f, p.detector.detect(&img).unwrap());
    }
    for (threshold, want_recall, want_precision) in [(0.5f32, 0.890, 0.838), (0.6, 0.877, 0.896)] {
        let (mut tp, mut n_gt, mut n_det) = (0, 0, 0);
        for f in 1..=795u32 {
            let g = gt_by_frame.get(&f).cloned().unwrap_or_default();
            let d: Vec<[f32; 4]> =
                dets[&f].iter().filter(|b| b.score > threshold).map(|b| [b.x1, b.y1, b.x2 - b.x1, b.y2 - b.y1]).collect();
            tp += greedy_matches(&g, &d);
            n_gt += g.len();
            n_det += d.len();
        }
        let (recall, precision) = (tp as f64 / n_gt as f64, tp as f64 / n_det as f64);
        println!("score > {threshold}: recall {recall:.4} precision {precision:.4} (reference {want_recall} / {want_precision})");
        assert!((recall - want_recall).abs() <= 0.01, "recall {recall:.4} at {threshold}");
        assert!((precision - want_precision).abs() <= 0.01, "precision {precision:.4} at {threshold}");
    }
}

struct Label {
    crop: String,
    /// Labelled after the orientation rule was designed (held out).
    held_out: bool,
    orientation: Option<Orientation>,
    visible: [bool; 4],
}

fn labels() -> Vec<Label> {
    let text = std::fs::read_to_string(root().join("tests/data/pets09_crop_labels.csv")).unwrap();
    let mut held_out = false;
    let mut out = Vec::new();
    for l in text.lines() {
        held_out |= l.starts_with("# second set");
        if l.starts_with('#') || l.starts_with("crop,") {
            continue;
        }
        out.push((held_out, l));
    }
    out.into_iter()
        .map(|(held_out, l)| {
            let f: Vec<&str> = l.split(',').collect();
            let orientation = match f[1] {
                "front" => Some(Orientation::Front),
                "back" => Some(Orientation::Back),
                _ => None,
            };
            Label { crop: f[0].into(), held_out, orientation, visible: [f[2] == "1", f[3] == "1", f[4] == "1", f[5] == "1"] }
        })
        .collect()
}

fn whole(img: &RgbImage) -> PersonBox {
    PersonBox { x1: 0.0, y1: 0.0, x2: img.width as f32, y2: img.height as f32, score: 1.0 }
}

/// The top `keep` of a crop, as if the image ended there.
fn top_part(img: &RgbImage, keep: f32) -> RgbImage {
    let h = ((img.height as f32) * keep) as u32;
    RgbImage { width: img.width, height: h, data: img.data[..(img.width * h * 3) as usize].to_vec() }
}

#[test]
fn parts_and_orientation_agree_with_hand_labels() {
    let crops = shared().join("data/pets09_s2l1/reid_crops");
    let mut cfg = config();
    cfg.keypoint_min_height = 0.0;
    let mut p = Perception::load(&cfg).unwrap();
    let labels = labels();
    assert!(labels.len() >= 40);
    let (mut o_ok, mut o_n, mut v_ok, mut v_n) = (0, 0, 0, 0);
    let (mut h_ok, mut h_n) = (0, 0);
    let mut confusion: BTreeMap<(String, String), usize> = BTreeMap::new();
    for l in &labels {
        let img = RgbImage::open(&crops.join(&l.crop)).unwrap();
        let d = p.describe(&img, &whole(&img)).unwrap();
        for k in 0..4 {
            v_n += 1;
            v_ok += usize::from(d.parts.visible[k] == l.visible[k]);
        }
        if let Some(want) = l.orientation {
            o_n += 1;
            o_ok += usize::from(d.orientation == want);
            if l.held_out {
                h_n += 1;
                h_ok += usize::from(d.orientation == want);
            }
            *confusion.entry((format!("{want:?}"), format!("{:?}", d.orientation))).or_default() += 1;
        }
    }
    let (o_acc, v_acc) = (o_ok as f64 / o_n as f64, v_ok as f64 / v_n as f64);
    println!("orientation accuracy {o_acc:.3} on {o_n} front/back crops ({confusion:?}), {h_ok}/{h_n} on the held-out set; part visibility agreement {v_acc:.3} over {v_n}");
    // Issue #3's target. Measured 0.903 (56/62) on the twice-labelled set; of the
    // six misses, two are a dark-skinned person facing the camera whose face the
    // skin-colour check does not see (parts.rs), four are persons seen from
    // behind that BlazePose reads as facing the camera and whose head region
    // holds skin-coloured pixels (fair or brown hair, the neck).
    assert!(o_acc >= 0.90, "orientation accuracy {o_acc:.3}");
    assert!(v_acc >= 0.9, "part visibility agreement {v_acc:.3}");
}

#[test]
fn a_crop_without_its_lower_body_has_no_legs_or_feet() {
    let crops = shared().join("data/pets09_s2l1/reid_crops");
    let mut cfg = config();
    cfg.keypoint_min_height = 0.0;
    let mut p = Perception::load(&cfg).unwrap();
    let (mut ok, mut n) = (0, 0);
    for l in labels().iter().filter(|l| l.visible.iter().all(|v| *v)) {
        let img = top_part(&RgbImage::open(&crops.join(&l.crop)).unwrap(), 0.45);
        let d = p.describe(&img, &whole(&img)).unwrap();
        n += 1;
        ok += usize::from(!d.parts.visible[2] && !d.parts.visible[3] && d.parts.visible[0]);
    }
    println!("upper-body crops: legs and feet invisible, head visible in {ok} of {n}");
    // Measured 77 of 88; floor just below.
    assert!(ok as f64 >= 0.85 * n as f64, "{ok} of {n}");
}

#[test]
fn bad_models_fail_at_load_naming_the_file_and_what_was_expected() {
    let models = shared().join("models");
    let missing = Path::new("/no/such/model.onnx");
    let e = YoloxDetector::load(missing, 1, 0.1, 0.45).err().expect("missing model").to_string();
    assert!(e.contains("/no/such/model.onnx") && e.contains("not found"), "{e}");
    let not_onnx = root().join("configs/rpf.toml");
    let e = YoloxDetector::load(&not_onnx, 1, 0.1, 0.45).err().expect("not ONNX").to_string();
    assert!(e.contains("rpf.toml") && e.contains("not a loadable ONNX model"), "{e}");
    let wrong = models.join("blazepose_landmark_lite.onnx");
    let e = YoloxDetector::load(&wrong, 1, 0.1, 0.45).err().expect("NHWC input").to_string();
    assert!(e.contains("blazepose_landmark_lite.onnx") && e.contains("[1, 3, H, W]"), "{e}");
    let wrong = models.join("osnet_x0_25_market1501_featuremap.onnx");
    let e = rpf_perception::BlazePose::load(&wrong, 1).err().expect("NCHW input").to_string();
    assert!(e.contains("osnet_x0_25_market1501_featuremap.onnx") && e.contains("[1, 256, 256, 3]"), "{e}");
}

#[test]
fn boxes_too_small_or_too_weak_get_no_keypoints_and_say_so() {
    let mut p = Perception::load(&config()).unwrap();
    let img = RgbImage::open(&shared().join("data/pets09_s2l1/img1/000001.jpg")).unwrap();
    let small = PersonBox { x1: 10.0, y1: 10.0, x2: 20.0, y2: 40.0, score: 0.9 };
    let d = p.describe(&img, &small).unwrap();
    assert_eq!(d.keypoint_status, rpf_proto::KeypointStatus::TooSmall);
    assert!(d.keypoints.is_empty());
    let weak = PersonBox { x1: 10.0, y1: 10.0, x2: 60.0, y2: 160.0, score: 0.2 };
    let d = p.describe(&img, &weak).unwrap();
    assert_eq!(d.keypoint_status, rpf_proto::KeypointStatus::NotRequested);
    assert!(d.low_score);
    // A real person gets all 33 landmarks, in image pixels near its box.
    let frame = p.process(&img, 0).unwrap();
    let person = frame.persons.iter().find(|q| q.keypoint_status == rpf_proto::KeypointStatus::Computed).expect("a computed person");
    assert_eq!(person.keypoints.len(), 33);
    let nose = person.keypoints[0];
    assert!(nose.x >= person.bbox.x - 10.0 && nose.x <= person.bbox.x + person.bbox.w + 10.0, "{nose:?} vs {:?}", person.bbox);
}
