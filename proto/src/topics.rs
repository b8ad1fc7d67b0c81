//! Every topic of the data path: who publishes it, its message type and its QoS.

use std::marker::PhantomData;

use crate::envelope::Message;
use crate::messages::*;

/// Quality of service of a topic (docs/architecture.md §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Low-latency path: high priority, express, dropped under congestion (newest wins).
    Realtime,
    /// Must not be lost: reliable, blocking congestion control, background priority.
    Reliable,
    /// Must not be lost, and the sender resends what is not acknowledged:
    /// reliable, background priority, but dropped under congestion. Blocking
    /// would hold up everything else the publishing session sends through the
    /// same router while a slow link drains (reid's samples to a trainer over
    /// a radio link held its target answers for 4 s: `tests/fault_tolerance.rs`).
    Acknowledged,
    /// As `Reliable`, and the publisher answers queries with its latest message,
    /// so a subscriber that joins late starts from the current value.
    Latched,
}

/// A topic: `rpf/<robot>/<service>/<name>` carrying messages of type `M`.
#[derive(Debug)]
pub struct Topic<M> {
    pub service: &'static str,
    pub name: &'static str,
    pub qos: Qos,
    _message: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M: Message> Topic<M> {
    pub const fn new(service: &'static str, name: &'static str, qos: Qos) -> Self {
        Topic { service, name, qos, _message: PhantomData }
    }

    pub fn key(&self, keys: &crate::Keys) -> String {
        keys.topic(self.service, self.name)
    }
}

pub const FRAMES: Topic<Frame> = Topic::new("camera", "frames", Qos::Realtime);
pub const DETECTIONS: Topic<Detections> = Topic::new("perception", "detections", Qos::Realtime);
pub const TRACKS: Topic<Tracks> = Topic::new("tracker", "tracks", Qos::Realtime);
pub const TARGET: Topic<TargetState> = Topic::new("reid", "target", Qos::Realtime);
pub const SAMPLES: Topic<TrainingSamples> = Topic::new("reid", "samples", Qos::Acknowledged);
pub const WEIGHTS: Topic<ModelWeights> = Topic::new("trainer", "weights", Qos::Latched);
pub const SAMPLES_ACK: Topic<SamplesAck> = Topic::new("trainer", "samples_ack", Qos::Reliable);
pub const TRAINER_STATUS: Topic<TrainerStatus> = Topic::new("trainer", "status", Qos::Realtime);
pub const CMD_VEL: Topic<VelocityCommand> = Topic::new("follower", "cmd_vel", Qos::Realtime);

/// The services of the pipeline, in data-path order.
pub const SERVICES: [&str; 6] = ["camera", "perception", "tracker", "reid", "trainer", "follower"];
