//! RPF-ReID on real PETS09 frames with ground-truth boxes as tracks: it locks
//! on, learns, notices the target's id vanish, and never takes another person
//! for the target; whether (and when) it re-identifies the target under its new
//! id with the pretrained extractor alone is printed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rpf_proto::{BBox, LifecycleState, PersonDetection, Track};
use rpf_reid::patch::RgbView;
use rpf_reid::target_reid::TargetReid;
use rpf_reid::target_selection::InitialTarget;
use rpf_reid::ReidConfig;

fn shared() -> PathBuf {
    std::env::var_os("RPF_SHARED").map(PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

fn gt() -> BTreeMap<u32, Vec<(u64, BBox)>> {
    let text = std::fs::read_to_string(shared().join("data/pets09_s2l1/gt/gt.txt")).unwrap();
    let mut out: BTreeMap<u32, Vec<(u64, BBox)>> = BTreeMap::new();
    for l in text.lines() {
        let f: Vec<f32> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
        if f[6] == 1.0 {
            out.entry(f[0] as u32).or_default().push((f[1] as u64, BBox { x: f[2], y: f[3], w: f[4], h: f[5] }));
        }
    }
    out
}

#[test]
fn locks_on_learns_notices_the_loss_and_never_takes_another_person() {
    let config = ReidConfig {
        weights: shared().join("models/osnet_x0_25_market1501.safetensors").display().to_string(),
        onnx_featuremap: shared().join("models/osnet_x0_25_market1501_featuremap.onnx").display().to_string(),
        ..ReidConfig::default()
    };
    // Identity 1 from its first frame; hidden for 20 frames after 60, then back under a new id.
    let target = 1u64;
    let gt = gt();
    let first = *gt.iter().find(|(_, v)| v.iter().any(|(id, _)| *id == target)).unwrap().0;
    let mut reid = TargetReid::new(&config, InitialTarget::TrackId(target), tch::Device::Cpu).unwrap();
    let (hide_from, hide_to, last) = (first + 60, first + 80, first + 140);
    let mut states = Vec::new();
    for f in first..=last {
        let img = image::open(shared().join(format!("data/pets09_s2l1/img1/{f:06}.jpg"))).unwrap().into_rgb8();
        let tracks: Vec<Track> = gt[&f]
            .iter()
            .filter(|(id, _)| !(*id == target && (hide_from..hide_to).contains(&f)))
            .map(|(id, b)| {
                let id = if *id == target && f >= hide_to { 1000 + target } else { *id };
                Track {
                    id,
                    bbox: *b,
                    age: 10,
                    detection: PersonDetection { bbox: *b, score: 1.0, parts: full_body(), ..Default::default() },
                    ..Default::default()
                }
            })
            .collect();
        let view = RgbView { width: img.width(), height: img.height(), data: img.as_raw() };
        let r = reid.process(f as u64, view, &tracks);
        let tscore = r.state.scores.iter().find(|s| s.track_id == target || s.track_id == 1000 + target).map(|s| s.score);
        let best_other = r.state.scores.iter().filter(|s| s.track_id != target && s.track_id != 1000 + target).map(|s| s.score).fold(f32::NAN, f32::max);
        if f % 3 == 0 {
            println!("DBG {f} target {tscore:?} best other {best_other:.2} n {}", tracks.len());
        }
        states.push((f, r.state.state, r.state.target_id, r.state.confidence));
    }
    let at = |f: u32| *states.iter().find(|s| s.0 == f).unwrap();
    // Locks on and learns.
    let early: Vec<_> = states.iter().filter(|s| s.0 >= first + 12 && s.0 < first + 60).collect();
    assert!(early.iter().all(|s| s.1 == LifecycleState::Tracking && s.2 == Some(target)), "{early:?}");
    let mean_conf = early.iter().map(|s| s.3).sum::<f32>() / early.len() as f32;
    assert!(mean_conf > 0.6, "mean confidence while tracking {mean_conf:.2}");
    // The id vanishing is noticed at once, and nothing is learnt meanwhile.
    assert_eq!(at(hide_from).1, LifecycleState::Reidentifying);
    // Never another person as the target.
    let wrong: Vec<_> = states.iter().filter(|s| s.2.is_some_and(|id| id != target && id != 1000 + target)).collect();
    assert!(wrong.is_empty(), "wrong target in {} frames: {:?}", wrong.len(), wrong.first());
    match states.iter().find(|s| s.0 >= hide_to && s.1 == LifecycleState::Tracking) {
        Some(s) => println!("re-identified under the new id at frame {} ({} frames after reappearing)", s.0, s.0 - hide_to),
        None => println!("not re-identified within {} frames with the pretrained extractor", last - hide_to),
    }
    println!("mean confidence while tracking {mean_conf:.2}");
}

fn full_body() -> rpf_proto::BodyParts {
    rpf_proto::BodyParts {
        visible: [true; 4],
        extents: [(0.0, 0.18), (0.18, 0.55), (0.5, 0.9), (0.85, 1.0)].map(|(top, bottom)| rpf_proto::PartExtent { top, bottom }),
    }
}
