//! RPF-ReID as a service. Tracks arrive after their frame; the frame's pixels
//! are kept for a short while by sequence number and decoded only when its
//! tracks come. A `TargetState` goes out for every `Tracks`; samples go to the
//! trainer on learning frames through the [`SampleOutbox`] (kept until
//! acknowledged); trainer weights are taken between frames and never hold a
//! frame up (a bad update is logged and the old weights stay). When a trainer
//! appears (started, restarted, or its link came back; see [`TrainerPresence`])
//! its latest weights are asked for and the unacknowledged samples go again.
//! The state is snapshot periodically and on shutdown.
//!
//! Every `Tracks` is answered. When reid is behind (tracks queued while it
//! worked on a frame) it decides the newest and answers the older ones from
//! the tracker's ids ([`TargetReid::carry`]), so its output stays within a
//! frame of the camera instead of falling seconds behind; tracks whose frame
//! never came are answered the same way.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use rpf_proto::pubsub::{query_latest, Delivery, PubSubError, Publisher, Received, Subscriber};
use rpf_proto::topics::{FRAMES, SAMPLES, SAMPLES_ACK, TARGET, TRACKS, WEIGHTS};
use rpf_proto::{Frame, ModelWeights, TargetState, Tracks, TrainingSamples};
use rpf_runtime::Service;

use crate::outbox_journal::OutboxJournal;
use crate::patch::RgbView;
use crate::sample_outbox::SampleOutbox;
use crate::snapshot::SnapshotWriter;
use crate::target_reid::TargetReid;
use crate::trainer_presence::TrainerPresence;
use crate::ReidConfig;

/// Frames kept waiting for their tracks.
const FRAME_BUFFER: usize = 32;
/// How long tracks wait for their frame when it is not here yet: the frame
/// took another path (the camera's session, not the tracker's) and a loaded
/// host delays it; the tracks were made from it, so it is on its way.
const FRAME_WAIT: Duration = Duration::from_millis(250);

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    PubSub(#[from] PubSubError),
}

/// What the service does besides the frame path.
#[derive(Debug, Clone)]
pub struct ServiceOptions {
    /// Snapshot directory.
    pub snapshot_dir: PathBuf,
    pub snapshot_interval: Duration,
    pub sample_buffer: usize,
    pub sample_resend: Duration,
    /// Continue the sample chain journaled in the snapshot directory (the
    /// snapshot was restored: the same session); otherwise start a new one.
    pub continue_samples: bool,
}

impl ServiceOptions {
    pub fn from_config(c: &ReidConfig) -> ServiceOptions {
        ServiceOptions {
            snapshot_dir: PathBuf::from(&c.state_dir),
            snapshot_interval: Duration::from_millis(c.snapshot_interval_ms),
            sample_buffer: c.sample_buffer,
            sample_resend: Duration::from_millis(c.sample_resend_ms),
            continue_samples: false,
        }
    }
}

/// Applies trainer weights newer than those in use (or being built).
fn take_weights(reid: &mut TargetReid, w: &Received<ModelWeights>, weights: &Subscriber<ModelWeights>) {
    if w.msg.version <= reid.weights_version().max(reid.pending_version().unwrap_or(0)) {
        // The latched topic (and a resync query) repeats versions reid has already.
        return;
    }
    match reid.apply_weights(&w.msg) {
        Ok(()) => tracing::info!(version = w.msg.version, "applied trainer weights"),
        Err(e) => {
            weights.counters().count_dropped(1);
            tracing::warn!(error = %e, "kept the weights in use");
        }
    }
}

pub async fn run(service: &Service, reid: &mut TargetReid, options: &ServiceOptions) -> Result<(), ServiceError> {
    let (s, k, st) = (&service.session, &service.keys, &service.stats);
    let frames = Subscriber::declare(s, k, FRAMES, Delivery::All(FRAME_BUFFER), st).await?;
    let tracks = Subscriber::declare(s, k, TRACKS, Delivery::All(32), st).await?;
    let weights = Subscriber::declare(s, k, WEIGHTS, Delivery::KeepNewest(1), st).await?;
    let acks = Subscriber::declare(s, k, SAMPLES_ACK, Delivery::KeepNewest(16), st).await?;
    let target_pub = Publisher::declare(s, k, TARGET, st).await?;
    let (mut outbox, producer) = open_outbox(options, service.instance);
    let samples_pub = Publisher::declare(s, k, SAMPLES, st).await?.with_producer(producer);
    let trainer_alive = k.service_liveliness("trainer");
    // Live trainers, by liveliness token (history: those alive now count too),
    // checked by a census after every delete (see `trainer_presence`). Samples
    // go out only while one is reachable; any other subscriber (a monitor)
    // does not make the trainer reachable.
    let trainers = s
        .liveliness()
        .declare_subscriber(trainer_alive.clone())
        .history(true)
        .await
        .map_err(|e| PubSubError::Zenoh { key: trainer_alive.clone(), reason: e.to_string() })?;
    let mut presence = TrainerPresence::new(TRAINER_CENSUS_PERIOD);
    let (census_tx, mut census) = tokio::sync::mpsc::channel::<Option<BTreeSet<String>>>(2);
    let (resync_tx, mut resync) = tokio::sync::mpsc::channel::<Received<ModelWeights>>(2);
    let mut outbox_dropped = 0;
    let writer = SnapshotWriter::spawn(options.snapshot_dir.clone());
    let mut last_snapshot = Instant::now();
    let mut last_seq = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    let mut buffer: BTreeMap<u64, Frame> = BTreeMap::new();
    let mut shutdown = service.shutdown.clone();
    tracing::info!(weights_version = reid.weights_version(), state = ?reid.state(), "reid running (pretrained weights until a trainer publishes)");
    let result = loop {
        tokio::select! {
            _ = shutdown.wait() => break Ok(()),
            a = acks.recv() => {
                let a = a?;
                if a.msg.producer == producer {
                    outbox.ack(a.msg.seq, Instant::now());
                }
            }
            t = trainers.recv_async() => {
                let Ok(t) = t else { continue };
                let token = t.key_expr().as_str();
                if t.kind() == zenoh::sample::SampleKind::Put {
                    if presence.on_event(token, true) {
                        trainer_appeared(token, &mut outbox, service, &weights, &resync_tx);
                    }
                } else {
                    presence.on_event(token, false);
                    tracing::info!(trainer = %token, "trainer token gone; checking which trainers are alive");
                }
            }
            c = census.recv() => {
                let Some(c) = c else { continue };
                for token in presence.on_census(c) {
                    trainer_appeared(&token, &mut outbox, service, &weights, &resync_tx);
                }
                if !presence.reachable() {
                    tracing::debug!(unacknowledged_samples = outbox.unacknowledged(), "no trainer reachable; samples wait in the outbox");
                }
            }
            w = resync.recv() => {
                if let Some(w) = w {
                    take_weights(reid, &w, &weights);
                }
            }
            _ = tick.tick() => {
                if presence.census_due(Instant::now()) {
                    let (session, key, tx) = (s.clone(), trainer_alive.clone(), census_tx.clone());
                    tokio::spawn(async move { let _ = tx.send(trainer_census(&session, &key).await).await; });
                }
                flush_samples(&mut outbox, &samples_pub, presence.reachable()).await?;
            }
            f = frames.recv() => {
                let f = f?;
                buffer.insert(f.msg.seq, f.msg);
                while buffer.len() > FRAME_BUFFER {
                    buffer.pop_first();
                }
            }
            w = weights.recv() => {
                let w = w?;
                take_weights(reid, &w, &weights);
            }
            t = tracks.recv() => {
                let mut t = t?;
                let started = Instant::now();
                while let Some(newer) = tracks.try_recv() {
                    publish_carried(reid, &t, &target_pub).await?;
                    buffer.remove(&t.msg.frame_seq);
                    t = newer;
                }
                let seq = t.msg.frame_seq;
                // Frames published before the tracks may still be in flight.
                let mut frame = buffer.remove(&seq);
                if frame.is_none() {
                    while let Ok(Some(f)) = frames.recv_timeout(FRAME_WAIT).await {
                        let fseq = f.msg.seq;
                        if fseq == seq { frame = Some(f.msg); break; }
                        buffer.insert(fseq, f.msg);
                        if fseq > seq { break; }
                    }
                }
                let Some(frame) = frame else {
                    frames.counters().count_dropped(1);
                    tracing::warn!(seq, "no frame for these tracks; the target carried from the tracker's ids");
                    publish_carried(reid, &t, &target_pub).await?;
                    continue;
                };
                buffer.retain(|s, _| *s > seq);
                let rgb = match rpf_imaging::encoding::frame_rgb(&frame) {
                    Ok(rgb) => rgb,
                    Err(reason) => {
                        frames.counters().count_decode_error();
                        tracing::warn!(seq, %reason, "frame does not decode; the target carried from the tracker's ids");
                        publish_carried(reid, &t, &target_pub).await?;
                        continue;
                    }
                };
                let view = RgbView { width: frame.width, height: frame.height, data: &rgb };
                let result = tokio::task::block_in_place(|| reid.process(seq, view, &t.msg.tracks));
                // Journaled before the answer goes out: an answer that says "learned" is never lost to a kill.
                let learned = result.samples.is_some();
                if let Some(samples) = result.samples {
                    outbox.push(samples);
                }
                target_pub.put_with_seq(&result.state, seq, t.header.capture_ns).await?;
                last_seq = seq;
                if learned {
                    flush_samples(&mut outbox, &samples_pub, presence.reachable()).await?;
                }
                if outbox.dropped() > outbox_dropped {
                    samples_pub.counters().count_dropped(outbox.dropped() - outbox_dropped);
                    tracing::warn!(dropped = outbox.dropped(), bound = options.sample_buffer, "trainer unreachable; oldest samples dropped");
                    outbox_dropped = outbox.dropped();
                }
                if !options.snapshot_interval.is_zero() && last_snapshot.elapsed() >= options.snapshot_interval {
                    writer.offer(reid.snapshot(k.robot(), seq));
                    last_snapshot = Instant::now();
                }
                service.stats.record_processing(started.elapsed());
            }
        }
    };
    writer.finish(reid.snapshot(k.robot(), last_seq));
    tracing::info!(unacknowledged_samples = outbox.unacknowledged(), "reid state saved");
    result
}

/// The sample outbox and the producer id its chain goes under: the journaled
/// chain of the session this reid continues, or a new one under this process's
/// instance id. Either way journaled from here on.
fn open_outbox(options: &ServiceOptions, instance: u64) -> (SampleOutbox, u64) {
    let dir = &options.snapshot_dir;
    let recovered = if options.continue_samples {
        OutboxJournal::recover(dir, options.sample_buffer).unwrap_or_else(|e| {
            tracing::warn!(error = %e, "sample outbox journal not readable; starting a new sample chain");
            None
        })
    } else {
        None
    };
    let (mut outbox, producer) = match &recovered {
        Some(r) => {
            tracing::info!(producer = %format!("{:016x}", r.producer), unacknowledged_samples = r.pending.len(), next_seq = r.next_seq, torn_bytes = r.torn_bytes,
                "continuing the sample chain from the outbox journal");
            (SampleOutbox::resume(options.sample_buffer, options.sample_resend, r), r.producer)
        }
        None => (SampleOutbox::new(options.sample_buffer, options.sample_resend), instance),
    };
    match OutboxJournal::create(dir, producer, outbox.next_seq(), outbox.acked(), &outbox.pending()) {
        Ok(j) => outbox.attach_journal(j),
        Err(e) => tracing::warn!(error = %e, "sample outbox not journaled: a killed reid loses what the trainer has not acknowledged"),
    }
    (outbox, producer)
}

/// Answers tracks reid will not decide (see the module doc).
async fn publish_carried(reid: &TargetReid, t: &Received<Tracks>, target_pub: &Publisher<TargetState>) -> Result<(), PubSubError> {
    let state = reid.carry(t.msg.frame_seq, (t.msg.image_width, t.msg.image_height), &t.msg.tracks);
    target_pub.put_with_seq(&state, t.msg.frame_seq, t.header.capture_ns).await
}

/// How often to look for a trainer while none is seen.
const TRAINER_CENSUS_PERIOD: Duration = Duration::from_secs(2);

/// A trainer appeared (started, restarted, or its link is back): ask for its
/// latest weights, and send it everything it has not acknowledged.
fn trainer_appeared(
    token: &str,
    outbox: &mut SampleOutbox,
    service: &Service,
    weights: &Subscriber<ModelWeights>,
    resync_tx: &tokio::sync::mpsc::Sender<Received<ModelWeights>>,
) {
    tracing::info!(trainer = %token, unacknowledged_samples = outbox.unacknowledged(), "trainer reachable; asking for its latest weights");
    outbox.rewind();
    let (session, key, tx, counters) = (service.session.clone(), WEIGHTS.key(&service.keys), resync_tx.clone(), weights.counters_arc());
    tokio::spawn(async move {
        if let Ok(Some(w)) = query_latest::<ModelWeights>(&session, &key, Duration::from_secs(3), &counters).await {
            let _ = tx.send(w).await;
        }
    });
}

/// The trainers' liveliness tokens alive now (`None` if the query failed).
async fn trainer_census(session: &zenoh::Session, key: &str) -> Option<BTreeSet<String>> {
    let replies = session.liveliness().get(key).timeout(Duration::from_secs(2)).await.ok()?;
    let mut alive = BTreeSet::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            alive.insert(sample.key_expr().to_string());
        }
    }
    Some(alive)
}

/// Publishes what the outbox has due, if a trainer is reachable (its
/// liveliness token is seen, and something subscribes to the samples).
async fn flush_samples(outbox: &mut SampleOutbox, samples_pub: &Publisher<TrainingSamples>, trainer_alive: bool) -> Result<(), PubSubError> {
    if outbox.unacknowledged() == 0 {
        return Ok(());
    }
    let reachable = trainer_alive && samples_pub.has_subscribers().await?;
    // `Qos::Acknowledged`: a put does not wait for a slow link; what it drops goes again at the outbox's resend.
    for m in outbox.due(Instant::now(), reachable) {
        samples_pub.put_with_seq(&m, m.frame_seq, rpf_proto::now_ns()).await?;
    }
    Ok(())
}
