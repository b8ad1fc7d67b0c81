//! What a scored frame's output was: one of reid's lifecycle states, or one
//! of the two states that only an evaluation has (the tracker alone locked on
//! a track; no target state arrived for the frame in realtime). `frames.jsonl`,
//! the plots and the annotated video all name it from here.

use rpf_proto::LifecycleState;

rpf_proto::named_enum! {
    #[derive(Default)]
    pub enum FrameState ("frame state") {
        /// No target chosen yet.
        #[default]
        Initial = "initial",
        InitialTraining = "initial-training",
        Tracking = "tracking",
        Reidentifying = "re-identifying",
        /// `--reid none`: the tracker alone, locked on the first track.
        Locked = "locked",
        /// Realtime: no target state arrived for this frame (dropped under load).
        NoOutput = "no-output",
    }
}

impl FrameState {
    /// Reid's lifecycle state, where this is one.
    pub fn lifecycle(self) -> Option<LifecycleState> {
        match self {
            FrameState::Initial => Some(LifecycleState::Initial),
            FrameState::InitialTraining => Some(LifecycleState::InitialTraining),
            FrameState::Tracking => Some(LifecycleState::Tracking),
            FrameState::Reidentifying => Some(LifecycleState::Reidentifying),
            FrameState::Locked | FrameState::NoOutput => None,
        }
    }
}

impl From<LifecycleState> for FrameState {
    fn from(s: LifecycleState) -> FrameState {
        match s {
            LifecycleState::Initial => FrameState::Initial,
            LifecycleState::InitialTraining => FrameState::InitialTraining,
            LifecycleState::Tracking => FrameState::Tracking,
            LifecycleState::Reidentifying => FrameState::Reidentifying,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_json_name_is_the_display_name_and_reads_back() {
        for &s in FrameState::ALL {
            let json = serde_json::to_string(&s).unwrap();
            assert_eq!(json, format!("\"{s}\""));
            assert_eq!(serde_json::from_str::<FrameState>(&json).unwrap(), s);
            if let Some(l) = s.lifecycle() {
                assert_eq!(FrameState::from(l), s);
            }
        }
        assert!(serde_json::from_str::<FrameState>("\"tracked\"").is_err());
    }
}
