//! Real PETS09 crops as trainer samples.

use std::path::{Path, PathBuf};

use rpf_proto::{BodyParts, Orientation, PartExtent, SampleLabel};
use rpf_trainer::sample::Sample;

pub fn shared() -> PathBuf {
    let p = std::env::var_os("RPF_SHARED").map(PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    assert!(p.join("models").is_dir(), "shared models not found at {}", p.display());
    p
}

/// Every part visible at the default body proportions (the crops are whole people).
pub fn full_body() -> BodyParts {
    BodyParts { visible: [true; 4], extents: [(0.0, 0.18), (0.18, 0.55), (0.5, 0.9), (0.85, 1.0)].map(|(top, bottom)| PartExtent { top, bottom }) }
}

/// The crops of one identity (`reid_crops/<id>`), 128×256 RGB, in frame order.
pub fn crops(id: u32) -> Vec<Vec<u8>> {
    let dir = shared().join(format!("data/pets09_s2l1/reid_crops/{id:03}"));
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).flatten().map(|e| e.path()).collect();
    files.sort();
    files.iter().map(|f| image::open(f).unwrap().resize_exact(128, 256, image::imageops::FilterType::Triangle).into_rgb8().into_raw()).collect()
}

pub fn sample(rgb: Vec<u8>, label: SampleLabel) -> Sample {
    Sample { id: 0, label, orientation: Orientation::Unknown, parts: full_body(), frame_seq: 0, track_id: 0, width: 128, height: 256, rgb }
}

pub fn model_config() -> rpf_model::ModelSpec {
    rpf_model::ModelSpec { weights: shared().join("models/osnet_x0_25_market1501.safetensors").display().to_string(), ..Default::default() }
}
