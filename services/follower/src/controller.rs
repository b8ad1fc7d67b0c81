//! Target in the image → base velocity. Angular from the horizontal offset of
//! the box centre (offset −1 … 1 of half the image width; a target right of
//! centre turns right, i.e. negative z by REP-103); linear from the box height
//! against the height seen at lock-on (a smaller box = farther away = forward).
//! Each with a gain, a dead band and a limit; changes are bounded by the
//! acceleration limits while following. The robot never backs away from a
//! person who comes closer: linear is clamped at 0.
//!
//! A lost target (any state but tracking/initial-training, or no box) or a
//! target state older than `target_timeout_ms` is a stop at once — a stop is
//! a safety action, not a motion to be smoothed; the base's own deceleration
//! limits apply to it. A coasted box (reid carries the target through a few
//! frames the tracker lost it in, `TargetState::coasted`) is followed while
//! reid re-identifies: not stopping for every detection the detector misses
//! is what coasting is for. A box with a non-finite value or no area is a stop too
//! (NaN would pass every comparison and every `clamp`). While stopped, the
//! stop is repeated every `stop_repeat_ms`; a started follower stops first.
//! Times are the caller's monotonic nanoseconds.

use rpf_proto::{LifecycleState, StopReason, TargetState, VelocityCommand};

use crate::FollowerConfig;

#[derive(Debug, Clone)]
pub struct FollowController {
    config: FollowerConfig,
    /// (target track, its box height when it was locked on).
    reference: Option<(u64, f32)>,
    /// The last command and when it was given (ns).
    last: Option<(VelocityCommand, u64)>,
    /// When the newest target state arrived (ns).
    last_state_ns: Option<u64>,
}

fn dead_band(v: f32, band: f32) -> f32 {
    if v.abs() < band {
        0.0
    } else {
        v
    }
}

fn stop(frame_seq: u64, reason: StopReason) -> VelocityCommand {
    VelocityCommand { frame_seq, linear_x: 0.0, angular_z: 0.0, stop: Some(reason) }
}

impl FollowController {
    pub fn new(config: FollowerConfig) -> Self {
        FollowController { config, reference: None, last: None, last_state_ns: None }
    }

    pub fn config(&self) -> &FollowerConfig {
        &self.config
    }

    /// A new target state, received at `now_ns`.
    pub fn on_target(&mut self, s: &TargetState, now_ns: u64) -> VelocityCommand {
        self.last_state_ns = Some(now_ns);
        let following = matches!(s.state, LifecycleState::Tracking | LifecycleState::InitialTraining) || s.coasted;
        let (Some(id), Some(b), true) = (s.target_id, s.bbox, following) else {
            return self.give(stop(s.frame_seq, StopReason::TargetLost), now_ns);
        };
        // NaN passes `b.h <= 0.0` and survives `clamp`: a non-finite box must stop here.
        let finite = [b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite());
        if s.image_width == 0 || !finite || b.w <= 0.0 || b.h <= 0.0 {
            return self.give(stop(s.frame_seq, StopReason::InvalidTargetState), now_ns);
        }
        // A new lock-on (first, or after re-identification) sets the reference height.
        let reference = match self.reference {
            Some((rid, h)) if rid == id => h,
            _ => {
                self.reference = Some((id, b.h));
                b.h
            }
        };
        let c = &self.config;
        let half = s.image_width as f32 / 2.0;
        let offset = ((b.x + b.w / 2.0 - half) / half).clamp(-1.0, 1.0);
        let angular = (-c.angular_gain * dead_band(offset, c.angular_dead_band)).clamp(-c.max_angular, c.max_angular);
        let error = (reference - b.h) / reference;
        let linear = (c.linear_gain * dead_band(error, c.linear_dead_band)).clamp(0.0, c.max_linear);
        let cmd = self.limit_acceleration(VelocityCommand { frame_seq: s.frame_seq, linear_x: linear, angular_z: angular, stop: None }, now_ns);
        if !(cmd.linear_x.is_finite() && cmd.angular_z.is_finite()) {
            // Defence in depth (a NaN gain in the config): never command a non-finite velocity.
            return self.give(stop(s.frame_seq, StopReason::InvalidTargetState), now_ns);
        }
        self.give(cmd, now_ns)
    }

    /// The first command of a started follower: a stop, so that a base still
    /// moving on a previous instance's last command halts.
    pub fn start(&mut self, now_ns: u64) -> VelocityCommand {
        self.give(stop(0, StopReason::Startup), now_ns)
    }

    /// Called periodically while stopped: the last stop again once
    /// `stop_repeat_ms` have passed since it was given.
    pub fn repeat_stop(&mut self, now_ns: u64) -> Option<VelocityCommand> {
        let (cmd, at) = self.last?;
        let period = self.config.stop_repeat_ms * 1_000_000;
        if cmd.stop.is_none() || period == 0 || now_ns.saturating_sub(at) < period {
            return None;
        }
        self.last = Some((cmd, now_ns));
        Some(cmd)
    }

    /// Called periodically: a stop once the newest target state is older than the timeout.
    pub fn on_tick(&mut self, now_ns: u64) -> Option<VelocityCommand> {
        let stale = self.last_state_ns.is_none_or(|t| now_ns.saturating_sub(t) > self.config.target_timeout_ms * 1_000_000);
        let already = self.last.as_ref().is_some_and(|(c, _)| c.stop == Some(StopReason::StaleTargetState));
        if !stale || already || self.last.is_none() {
            return None;
        }
        let seq = self.last.as_ref().map_or(0, |(c, _)| c.frame_seq);
        self.reference = None;
        Some(self.give(stop(seq, StopReason::StaleTargetState), now_ns))
    }

    fn limit_acceleration(&self, mut cmd: VelocityCommand, now_ns: u64) -> VelocityCommand {
        let Some((prev, at)) = self.last else { return self.starting_from_rest(cmd) };
        if prev.stop.is_some() {
            return self.starting_from_rest(cmd);
        }
        let dt = (now_ns.saturating_sub(at) as f32 / 1e9).min(1.0);
        let step = |from: f32, to: f32, a: f32| from + (to - from).clamp(-a * dt, a * dt);
        cmd.linear_x = step(prev.linear_x, cmd.linear_x, self.config.max_linear_accel);
        cmd.angular_z = step(prev.angular_z, cmd.angular_z, self.config.max_angular_accel);
        cmd
    }

    /// Starting from a stop: no command jump beyond what one 100 ms step allows.
    fn starting_from_rest(&self, mut cmd: VelocityCommand) -> VelocityCommand {
        let dt = 0.1;
        cmd.linear_x = cmd.linear_x.clamp(-self.config.max_linear_accel * dt, self.config.max_linear_accel * dt);
        cmd.angular_z = cmd.angular_z.clamp(-self.config.max_angular_accel * dt, self.config.max_angular_accel * dt);
        cmd
    }

    fn give(&mut self, cmd: VelocityCommand, now_ns: u64) -> VelocityCommand {
        if cmd.stop.is_some() && cmd.stop != Some(StopReason::StaleTargetState) {
            // Lost: the next lock-on sets a new reference.
            self.reference = None;
        }
        self.last = Some((cmd, now_ns));
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::BBox;

    const MS: u64 = 1_000_000;

    fn state(seq: u64, x: f32, h: f32, st: LifecycleState) -> TargetState {
        TargetState {
            frame_seq: seq,
            state: st,
            target_id: Some(4),
            bbox: Some(BBox { x, y: 50.0, w: 40.0, h }),
            confidence: 0.8,
            image_width: 640,
            image_height: 360,
            scores: vec![],
            weights_version: 0,
            ..Default::default()
        }
    }

    fn config() -> FollowerConfig {
        FollowerConfig { max_linear_accel: 100.0, max_angular_accel: 100.0, ..FollowerConfig::default() }
    }

    #[test]
    fn centred_target_at_lock_on_height_needs_no_motion() {
        let mut c = FollowController::new(config());
        let cmd = c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
        assert_eq!((cmd.linear_x, cmd.angular_z, cmd.stop), (0.0, 0.0, None));
    }

    #[test]
    fn right_of_centre_turns_right_and_a_smaller_box_drives_forward_within_limits() {
        let mut c = FollowController::new(config());
        c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
        // Centre at 500 of 640: offset (500-320)/320 = 0.5625 → −0.5625 rad/s.
        let cmd = c.on_target(&state(1, 480.0, 150.0, LifecycleState::Tracking), 100 * MS);
        assert!((cmd.angular_z + 0.5625).abs() < 1e-5, "{cmd:?}");
        assert!((cmd.linear_x - 0.25).abs() < 1e-5, "(200-150)/200 = 0.25 m/s: {cmd:?}");
        // Far right and tiny: limits.
        let cmd = c.on_target(&state(2, 640.0, 20.0, LifecycleState::Tracking), 200 * MS);
        assert_eq!((cmd.linear_x, cmd.angular_z), (0.8, -1.0));
        // Closer than at lock-on: no backing away.
        let cmd = c.on_target(&state(3, 300.0, 300.0, LifecycleState::Tracking), 300 * MS);
        assert_eq!(cmd.linear_x, 0.0);
    }

    #[test]
    fn dead_bands_hold_small_errors_at_zero() {
        let mut c = FollowController::new(config());
        c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
        // Offset (335-320)/320 = 0.047 < 0.05; height error 0.04 < 0.05.
        let cmd = c.on_target(&state(1, 315.0, 192.0, LifecycleState::Tracking), 100 * MS);
        assert_eq!((cmd.linear_x, cmd.angular_z), (0.0, 0.0));
    }

    #[test]
    fn acceleration_is_limited_between_commands() {
        let mut c = FollowController::new(FollowerConfig::default());
        c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
        let mut prev = c.on_target(&state(1, 300.0, 200.0, LifecycleState::Tracking), 100 * MS);
        for i in 2..40u64 {
            let cmd = c.on_target(&state(i, 640.0, 20.0, LifecycleState::Tracking), i * 100 * MS);
            assert!(cmd.linear_x - prev.linear_x <= 0.5 * 0.1 + 1e-6, "{prev:?} → {cmd:?}");
            assert!((cmd.angular_z - prev.angular_z).abs() <= 2.0 * 0.1 + 1e-6);
            prev = cmd;
        }
        assert_eq!((prev.linear_x, prev.angular_z), (0.8, -1.0), "reaches the limits eventually");
    }

    #[test]
    fn a_coasted_box_is_followed_and_a_reidentifying_one_without_it_is_a_stop() {
        let mut c = FollowController::new(config());
        c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
        let mut coasted = state(1, 480.0, 150.0, LifecycleState::Reidentifying);
        coasted.coasted = true;
        let cmd = c.on_target(&coasted, 100 * MS);
        assert_eq!(cmd.stop, None, "{cmd:?}");
        assert!((cmd.angular_z + 0.5625).abs() < 1e-5, "steered by the coasted box: {cmd:?}");
        let not_coasted = state(2, 480.0, 150.0, LifecycleState::Reidentifying);
        assert_eq!(c.on_target(&not_coasted, 200 * MS).stop, Some(StopReason::TargetLost));
    }

    #[test]
    fn loss_stops_at_once_and_a_stale_state_stops_after_the_timeout() {
        let mut c = FollowController::new(config());
        c.on_target(&state(0, 600.0, 100.0, LifecycleState::Tracking), 0);
        let mut lost = state(1, 0.0, 0.0, LifecycleState::Reidentifying);
        lost.target_id = None;
        lost.bbox = None;
        assert_eq!(c.on_target(&lost, 100 * MS).stop, Some(StopReason::TargetLost));
        c.on_target(&state(2, 600.0, 100.0, LifecycleState::Tracking), 200 * MS);
        assert_eq!(c.on_tick(600 * MS), None, "400 ms: within the 500 ms timeout");
        let s = c.on_tick(701 * MS).expect("stale after 501 ms");
        assert_eq!((s.linear_x, s.angular_z, s.stop), (0.0, 0.0, Some(StopReason::StaleTargetState)));
        assert_eq!(c.on_tick(800 * MS), None, "said once");
    }

    #[test]
    fn a_non_finite_or_empty_box_stops_and_never_commands_nan() {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for field in 0..4 {
                let mut c = FollowController::new(config());
                c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
                let mut s = state(1, 480.0, 150.0, LifecycleState::Tracking);
                let b = s.bbox.as_mut().unwrap();
                *[&mut b.x, &mut b.y, &mut b.w, &mut b.h][field] = bad;
                let cmd = c.on_target(&s, 100 * MS);
                assert_eq!((cmd.linear_x, cmd.angular_z, cmd.stop), (0.0, 0.0, Some(StopReason::InvalidTargetState)), "{bad} in field {field}");
                // The next good state is a new lock-on, from rest.
                let cmd = c.on_target(&state(2, 300.0, 200.0, LifecycleState::Tracking), 200 * MS);
                assert!(cmd.stop.is_none() && cmd.linear_x.is_finite() && cmd.angular_z.is_finite(), "{cmd:?}");
            }
        }
        let mut c = FollowController::new(config());
        let mut s = state(0, 300.0, 200.0, LifecycleState::Tracking);
        s.bbox.as_mut().unwrap().w = 0.0;
        assert_eq!(c.on_target(&s, 0).stop, Some(StopReason::InvalidTargetState));
        // A NaN gain in the config cannot get through either.
        let mut c = FollowController::new(FollowerConfig { angular_gain: f32::NAN, ..config() });
        c.on_target(&state(0, 300.0, 200.0, LifecycleState::Tracking), 0);
        let cmd = c.on_target(&state(1, 480.0, 150.0, LifecycleState::Tracking), 100 * MS);
        assert_eq!(cmd.stop, Some(StopReason::InvalidTargetState), "{cmd:?}");
    }

    #[test]
    fn a_started_follower_stops_first_and_repeats_a_stop_until_it_moves_again() {
        let mut c = FollowController::new(config());
        assert_eq!(c.start(0).stop, Some(StopReason::Startup));
        assert_eq!(c.repeat_stop(499 * MS), None);
        assert_eq!(c.repeat_stop(500 * MS).map(|s| s.stop), Some(Some(StopReason::Startup)));
        assert_eq!(c.repeat_stop(900 * MS), None, "the period counts from the last one sent");
        assert!(c.repeat_stop(1000 * MS).is_some());
        // Following: nothing to repeat.
        c.on_target(&state(1, 300.0, 200.0, LifecycleState::Tracking), 1100 * MS);
        assert_eq!(c.repeat_stop(5000 * MS), None);
        // A loss: that stop is repeated, with its reason.
        let mut lost = state(2, 0.0, 0.0, LifecycleState::Reidentifying);
        lost.bbox = None;
        c.on_target(&lost, 6000 * MS);
        assert_eq!(c.repeat_stop(6500 * MS).and_then(|s| s.stop), Some(StopReason::TargetLost));
        // stop_repeat_ms = 0: once.
        let mut c = FollowController::new(FollowerConfig { stop_repeat_ms: 0, ..config() });
        c.start(0);
        assert_eq!(c.repeat_stop(10_000 * MS), None);
    }
}
