//! The follower as a service: the newest `TargetState` in, a `VelocityCommand`
//! out for each, plus the same command for a ROS 2 base (`crate::ros2`); a 50 ms tick stops the robot when target states stop coming and
//! repeats a stop while stopped; a stop is the first thing it says when it
//! starts and the last when it shuts down. Its clock is monotonic (a wall-clock
//! step must neither fake nor hide a stale target). Under systemd it says when
//! it is ready and pets the watchdog from that tick: a follower whose loop hangs
//! (a send that never returns, a stuck runtime) is killed and restarted, and the
//! restarted one starts with a stop.

use std::time::Duration;

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{CMD_VEL, TARGET};
use rpf_proto::{StopReason, VelocityCommand};
use rpf_runtime::Service;

use crate::controller::FollowController;
use crate::ros2::{Ros2Error, Ros2Publisher};
use crate::FollowerConfig;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    PubSub(#[from] PubSubError),
    #[error(transparent)]
    Ros2(#[from] Ros2Error),
}

struct Outputs {
    cmd: Publisher<VelocityCommand>,
    ros2: Ros2Publisher,
}

impl Outputs {
    /// `capture_ns`: the capture time of the frame the command answers (now, for a stop of the follower's own).
    async fn send(&mut self, cmd: &VelocityCommand, capture_ns: u64) -> Result<(), ServiceError> {
        self.cmd.put(cmd, capture_ns).await?;
        self.ros2.send(cmd, capture_ns).await?;
        Ok(())
    }
}

pub async fn run(service: &Service, config: &FollowerConfig) -> Result<(), ServiceError> {
    let sub = Subscriber::declare(&service.session, &service.keys, TARGET, Delivery::KeepNewest(1), &service.stats).await?;
    let ros2 = Ros2Publisher::declare(&service.session, service.keys.robot(), &config.ros2).await?;
    let mut out = Outputs { cmd: Publisher::declare(&service.session, &service.keys, CMD_VEL, &service.stats).await?, ros2 };
    let mut controller = FollowController::new(config.clone());
    let origin = std::time::Instant::now();
    let now = || origin.elapsed().as_nanos() as u64;
    out.send(&controller.start(now()), rpf_proto::now_ns()).await?;
    let mut systemd = rpf_runtime::systemd_notify::Notifier::from_env();
    if let Some(n) = &mut systemd {
        n.ready();
        n.pet();
        tracing::info!(watchdog = ?n.watchdog(), "told systemd the follower is ready");
    }
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut shutdown = service.shutdown.clone();
    tracing::info!(ros2 = %out.ros2.key(), transport = ?config.ros2.transport, message = ?config.ros2.message, timeout_ms = config.target_timeout_ms, "follower running (stopped until a target state comes)");
    loop {
        tokio::select! {
            _ = shutdown.wait() => {
                if let Some(n) = &systemd {
                    n.stopping();
                }
                let seq = 0;
                out.send(&VelocityCommand { frame_seq: seq, linear_x: 0.0, angular_z: 0.0, stop: Some(StopReason::Shutdown) }, rpf_proto::now_ns()).await?;
                return Ok(());
            }
            r = sub.recv() => {
                let r = r?;
                let started = std::time::Instant::now();
                let cmd = controller.on_target(&r.msg, now());
                out.send(&cmd, r.header.capture_ns).await?;
                service.stats.record_processing(started.elapsed());
            }
            _ = tick.tick() => {
                if let Some(n) = &mut systemd {
                    n.pet();
                }
                if let Some(cmd) = controller.on_tick(now()) {
                    tracing::warn!(timeout_ms = config.target_timeout_ms, "no target state within the timeout: stop");
                    out.send(&cmd, rpf_proto::now_ns()).await?;
                } else if let Some(cmd) = controller.repeat_stop(now()) {
                    out.send(&cmd, rpf_proto::now_ns()).await?;
                }
            }
        }
    }
}
