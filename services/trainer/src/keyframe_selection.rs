//! Loss-guided keyframe selection (Eq. 5, after iMAP): a target sample enters
//! the long-term memory only if its loss under the extractor as it stands right
//! after the last training step exceeds that step's loss by δ_l — it tells the
//! model something it does not know yet. Temporally adjacent, near-identical
//! crops do not, so they stay out of L.
//!
//! The "frozen copy taken right after the last step" needs no copy here: the
//! trainer measures the pending samples' losses in the forward pass of the
//! next step, before its update, i.e. with exactly those weights.

#[derive(Debug, Clone)]
pub struct KeyframeSelector {
    delta_l: f32,
    /// l_t: the loss of the last training step.
    last_step_loss: Option<f32>,
    pub evaluated: u64,
    pub accepted: u64,
}

impl KeyframeSelector {
    pub fn new(delta_l: f32) -> Self {
        KeyframeSelector { delta_l, last_step_loss: None, evaluated: 0, accepted: 0 }
    }

    /// δ = loss − l_t > δ_l. Before any step nothing is known, so a sample is informative.
    pub fn is_keyframe(&mut self, sample_loss: f32) -> bool {
        self.evaluated += 1;
        let keep = match self.last_step_loss {
            None => true,
            Some(l_t) => sample_loss - l_t > self.delta_l,
        };
        if keep {
            self.accepted += 1;
        }
        keep
    }

    pub fn record_step(&mut self, loss: f32) {
        self.last_step_loss = Some(loss);
    }

    pub fn last_step_loss(&self) -> Option<f32> {
        self.last_step_loss
    }

    pub fn acceptance_rate(&self) -> f32 {
        if self.evaluated == 0 {
            0.0
        } else {
            self.accepted as f32 / self.evaluated as f32
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_is_strict() {
        let mut k = KeyframeSelector::new(0.02);
        assert!(k.is_keyframe(5.0), "nothing learned yet");
        k.record_step(1.0);
        assert!(!k.is_keyframe(1.02));
        assert!(!k.is_keyframe(0.5));
        assert!(k.is_keyframe(1.03));
        assert_eq!((k.evaluated, k.accepted), (4, 2));
        assert_eq!(k.acceptance_rate(), 0.5);
    }
}
