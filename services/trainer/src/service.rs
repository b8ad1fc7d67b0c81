//! The trainer as a service: `TrainingSamples` in (handed to the worker),
//! `ModelWeights` out on a latched topic (a reid that starts later gets the
//! newest version at once), `TrainerStatus` out about once a second.

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{SAMPLES, TRAINER_STATUS, WEIGHTS};
use rpf_runtime::Service;

use crate::worker::Worker;

pub async fn run(service: &Service, worker: &mut Worker) -> Result<(), PubSubError> {
    let (s, k, st) = (&service.session, &service.keys, &service.stats);
    let samples = Subscriber::declare(s, k, SAMPLES, Delivery::All(256), st).await?;
    let weights_pub = Publisher::declare(s, k, WEIGHTS, st).await?;
    let status_pub = Publisher::declare(s, k, TRAINER_STATUS, st).await?;
    let mut shutdown = service.shutdown.clone();
    if let Some(w) = worker.weights.borrow_and_update().clone() {
        weights_pub.put(&w, rpf_proto::now_ns()).await?;
    }
    loop {
        tokio::select! {
            _ = shutdown.wait() => return Ok(()),
            m = samples.recv() => {
                let m = m?;
                if !worker.offer(m.msg) {
                    samples.counters().count_dropped(1);
                    tracing::warn!(seq = m.header.seq, dropped = worker.dropped(), "training queue full; learning frame dropped");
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
