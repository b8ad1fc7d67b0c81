//! A labelled sample as the trainer keeps it: the patch and what perception and
//! reid said about it, under an id the trainer assigns on arrival (ids of
//! different reid instances could collide; the trainer's never do).

use std::sync::Arc;

use rpf_proto::{BodyParts, Orientation, SampleLabel, TrainingSample};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub id: u64,
    pub label: SampleLabel,
    pub orientation: Orientation,
    pub parts: BodyParts,
    pub frame_seq: u64,
    pub track_id: u64,
    pub width: u32,
    pub height: u32,
    /// Packed RGB, `width × height`.
    #[serde(with = "serde_bytes")]
    pub rgb: Vec<u8>,
}

impl Sample {
    pub fn from_wire(id: u64, s: &TrainingSample) -> Arc<Sample> {
        Arc::new(Sample {
            id,
            label: s.label,
            orientation: s.orientation,
            parts: s.parts,
            frame_seq: s.frame_seq,
            track_id: s.track_id,
            width: s.patch.width,
            height: s.patch.height,
            rgb: s.patch.rgb.clone(),
        })
    }

    pub fn buffer(&self) -> BufferKey {
        BufferKey::of(self.label, self.orientation)
    }

    pub fn is_target(&self) -> bool {
        self.label == SampleLabel::Target
    }
}

/// The four class-and-orientation buffers each memory is split into, like the
/// authors' code; an unknown orientation counts as front.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum BufferKey {
    TargetFront,
    TargetBack,
    OtherFront,
    OtherBack,
}

impl BufferKey {
    pub const ALL: [BufferKey; 4] = [BufferKey::TargetFront, BufferKey::TargetBack, BufferKey::OtherFront, BufferKey::OtherBack];

    pub fn of(label: SampleLabel, orientation: Orientation) -> BufferKey {
        let back = orientation == Orientation::Back;
        match (label, back) {
            (SampleLabel::Target, false) => BufferKey::TargetFront,
            (SampleLabel::Target, true) => BufferKey::TargetBack,
            (SampleLabel::Other, false) => BufferKey::OtherFront,
            (SampleLabel::Other, true) => BufferKey::OtherBack,
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn is_target(self) -> bool {
        matches!(self, BufferKey::TargetFront | BufferKey::TargetBack)
    }

    /// e.g. "front/target".
    pub fn name(self) -> &'static str {
        match self {
            BufferKey::TargetFront => "front/target",
            BufferKey::TargetBack => "back/target",
            BufferKey::OtherFront => "front/other",
            BufferKey::OtherBack => "back/other",
        }
    }
}
