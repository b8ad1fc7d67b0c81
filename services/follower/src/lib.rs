//! The follower service: the target's image position and box height →
//! velocity commands, as rpf's `VelocityCommand` and as a ROS 2 `Twist` or
//! `TwistStamped`.
//!
//! - [`controller`]: gains, dead bands, limits, acceleration limits, stops;
//! - [`twist`]: the messages' CDR encoding;
//! - [`ros2`]: the key, attachment and graph tokens a ROS 2 base needs, over
//!   a zenoh–DDS bridge or rmw_zenoh;
//! - [`service`]: `reid/target` in, `follower/cmd_vel` and the ROS 2 command out.

pub mod controller;
pub mod ros2;
pub mod service;
pub mod twist;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerConfig {
    /// rad/s per unit of horizontal offset (offset in [-1, 1] of half the image width).
    pub angular_gain: f32,
    /// m/s per unit of relative box-height error against the height at lock-on.
    pub linear_gain: f32,
    /// Offsets below this (same unit) give no turn.
    pub angular_dead_band: f32,
    /// Relative height errors below this give no forward motion.
    pub linear_dead_band: f32,
    pub max_linear: f32,
    pub max_angular: f32,
    /// m/s² and rad/s² limits on command changes.
    pub max_linear_accel: f32,
    pub max_angular_accel: f32,
    /// Stop when the newest target state is older than this.
    pub target_timeout_ms: u64,
    /// While stopped, the stop is sent again this often (0: once): a stop is
    /// published best-effort, and a base that missed it must hear it again.
    pub stop_repeat_ms: u64,
    /// The command for a ROS 2 base (`[follower.ros2]`).
    pub ros2: ros2::Ros2Config,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        FollowerConfig {
            angular_gain: 1.0,
            linear_gain: 1.0,
            angular_dead_band: 0.05,
            linear_dead_band: 0.05,
            max_linear: 0.8,
            max_angular: 1.0,
            max_linear_accel: 0.5,
            max_angular_accel: 2.0,
            target_timeout_ms: 500,
            stop_repeat_ms: 500,
            ros2: ros2::Ros2Config::default(),
        }
    }
}
