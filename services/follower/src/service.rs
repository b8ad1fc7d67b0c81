//! The follower as a service: the newest `TargetState` in, a `VelocityCommand`
//! out for each, plus the same command as a ROS 2 `Twist` on the configured
//! key; a 50 ms tick stops the robot when target states stop coming and
//! repeats a stop while stopped; a stop is the first thing it says when it
//! starts and the last when it shuts down. Its clock is monotonic (a wall-clock
//! step must neither fake nor hide a stale target).

use std::time::Duration;

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{CMD_VEL, TARGET};
use rpf_proto::{StopReason, VelocityCommand};
use rpf_runtime::Service;

use crate::controller::FollowController;
use crate::twist::encode_twist;
use crate::FollowerConfig;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    PubSub(#[from] PubSubError),
    #[error("ROS 2 Twist on {key}: {reason}")]
    Twist { key: String, reason: String },
}

struct Outputs<'a> {
    cmd: Publisher<VelocityCommand>,
    twist: zenoh::pubsub::Publisher<'a>,
    twist_key: String,
}

impl Outputs<'_> {
    async fn send(&self, cmd: &VelocityCommand) -> Result<(), ServiceError> {
        self.cmd.put(cmd, rpf_proto::now_ns()).await?;
        self.twist.put(encode_twist(cmd)).await.map_err(|e| ServiceError::Twist { key: self.twist_key.clone(), reason: e.to_string() })?;
        Ok(())
    }
}

pub async fn run(service: &Service, config: &FollowerConfig) -> Result<(), ServiceError> {
    let sub = Subscriber::declare(&service.session, &service.keys, TARGET, Delivery::KeepNewest(1), &service.stats).await?;
    let twist_key = config.ros2_key.replace("{robot}", service.keys.robot());
    let twist = service
        .session
        .declare_publisher(twist_key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .await
        .map_err(|e| ServiceError::Twist { key: twist_key.clone(), reason: e.to_string() })?;
    let out = Outputs { cmd: Publisher::declare(&service.session, &service.keys, CMD_VEL, &service.stats).await?, twist, twist_key };
    let mut controller = FollowController::new(config.clone());
    let origin = std::time::Instant::now();
    let now = || origin.elapsed().as_nanos() as u64;
    out.send(&controller.start(now())).await?;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut shutdown = service.shutdown.clone();
    tracing::info!(twist = %out.twist_key, timeout_ms = config.target_timeout_ms, "follower running (stopped until a target state comes)");
    loop {
        tokio::select! {
            _ = shutdown.wait() => {
                let seq = 0;
                out.send(&VelocityCommand { frame_seq: seq, linear_x: 0.0, angular_z: 0.0, stop: Some(StopReason::Shutdown) }).await?;
                return Ok(());
            }
            r = sub.recv() => {
                let r = r?;
                let started = std::time::Instant::now();
                let cmd = controller.on_target(&r.msg, now());
                out.send(&cmd).await?;
                service.stats.record_processing(started.elapsed());
            }
            _ = tick.tick() => {
                if let Some(cmd) = controller.on_tick(now()) {
                    tracing::warn!(timeout_ms = config.target_timeout_ms, "no target state within the timeout: stop");
                    out.send(&cmd).await?;
                } else if let Some(cmd) = controller.repeat_stop(now()) {
                    out.send(&cmd).await?;
                }
            }
        }
    }
}
