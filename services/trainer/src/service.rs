//! The trainer as a service: `TrainingSamples` in (taken in order and once,
//! handed to the worker, acknowledged once the worker has them on disk),
//! `ModelWeights` out on a latched topic
//! (a reid that starts later gets the newest version at once), `TrainerStatus`
//! out about once a second.

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{SAMPLES, SAMPLES_ACK, TRAINER_STATUS, WEIGHTS};
use rpf_proto::SamplesAck;
use rpf_runtime::Service;

use crate::sample_intake::{Intake, SampleIntake};
use crate::worker::Worker;

pub async fn run(service: &Service, worker: &mut Worker) -> Result<(), PubSubError> {
    let (s, k, st) = (&service.session, &service.keys, &service.stats);
    let weights_pub = Publisher::declare(s, k, WEIGHTS, st).await?;
    let status_pub = Publisher::declare(s, k, TRAINER_STATUS, st).await?;
    let ack_pub = Publisher::declare(s, k, SAMPLES_ACK, st).await?;
    // The input last: a trainer seen subscribed to samples acknowledges and publishes.
    let samples = Subscriber::declare(s, k, SAMPLES, Delivery::All(256), st).await?;
    // What a restart recovered is taken already: a reid resending it gets it acknowledged, not taken twice.
    let mut intake = SampleIntake::from_chains(worker.durable.borrow().clone());
    let mut acked = std::collections::BTreeMap::<u64, u64>::new();
    let mut shutdown = service.shutdown.clone();
    if let Some(w) = worker.weights.borrow_and_update().clone() {
        weights_pub.put(&w, rpf_proto::now_ns()).await?;
    }
    loop {
        tokio::select! {
            _ = shutdown.wait() => return Ok(()),
            m = samples.recv() => {
                let m = m?;
                let producer = m.header.producer;
                let before = intake.last(producer);
                match intake.offer(producer, &m.msg) {
                    Intake::Take => {
                        if !worker.offer(producer, m.msg) {
                            // Not acknowledged: the reid sends it again.
                            intake.undo(producer, before);
                            samples.counters().count_dropped(1);
                            tracing::warn!(seq = m.header.seq, dropped = worker.dropped(), "training queue full; learning frame refused");
                        }
                    }
                    Intake::Duplicate => tracing::debug!(seq = m.header.seq, "samples taken before; acknowledged again"),
                    Intake::Gap => tracing::debug!(seq = m.header.seq, previous = ?m.msg.previous_seq, last = ?before, "samples after a gap; waiting for the resend"),
                }
                // What of this reid is on disk (a resend's acknowledgement may have been lost;
                // after a restart, what was recovered). Cumulative, so a lagging one is harmless.
                let durable = worker.durable.borrow().get(&producer).copied();
                if let Some(seq) = durable {
                    ack_pub.put(&SamplesAck { producer, seq }, rpf_proto::now_ns()).await?;
                    acked.insert(producer, seq);
                }
            }
            r = worker.durable.changed() => {
                if r.is_err() { return Ok(()); }
                let durable = worker.durable.borrow_and_update().clone();
                for (producer, seq) in durable {
                    if acked.get(&producer) != Some(&seq) {
                        ack_pub.put(&SamplesAck { producer, seq }, rpf_proto::now_ns()).await?;
                        acked.insert(producer, seq);
                    }
                }
            }
            r = worker.weights.changed() => {
                if r.is_err() { return Ok(()); }
                let w = worker.weights.borrow_and_update().clone();
                if let Some(w) = w {
                    weights_pub.put(&w, rpf_proto::now_ns()).await?;
                }
            }
            r = worker.status.changed() => {
                if r.is_err() { return Ok(()); }
                let status = worker.status.borrow_and_update().clone();
                status_pub.put(&status, rpf_proto::now_ns()).await?;
            }
        }
    }
}
