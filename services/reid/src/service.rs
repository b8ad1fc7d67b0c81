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
            tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "kept the weights in use");
        }
    }
}

/// The topics reid reads and writes.
struct Endpoints {
    frames: Subscriber<Frame>,
    tracks: Subscriber<Tracks>,
    weights: Subscriber<ModelWeights>,
    acks: Subscriber<rpf_proto::SamplesAck>,
    target: Publisher<TargetState>,
    samples: Publisher<TrainingSamples>,
    /// Key of the trainers' liveliness tokens.
    trainer_alive: String,
}

/// The service loop's state: one handler per event that `run` waits on.
struct ReidLoop<'a> {
    service: &'a Service,
    reid: &'a mut TargetReid,
    options: &'a ServiceOptions,
    io: Endpoints,
    outbox: SampleOutbox,
    /// The producer id this reid's sample chain goes under.
    producer: u64,
    outbox_dropped: u64,
    presence: TrainerPresence,
    census_tx: tokio::sync::mpsc::Sender<Option<BTreeSet<String>>>,
    resync_tx: tokio::sync::mpsc::Sender<Received<ModelWeights>>,
    /// Frames waiting for their tracks, by sequence number.
    buffer: BTreeMap<u64, Frame>,
    writer: SnapshotWriter,
    last_snapshot: Instant,
    last_seq: u64,
}

pub async fn run(service: &Service, reid: &mut TargetReid, options: &ServiceOptions) -> Result<(), ServiceError> {
    let (s, k, st) = (&service.session, &service.keys, &service.stats);
    let (outbox, producer) = open_outbox(options, service.instance);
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
        .map_err(|source| PubSubError::Zenoh { key: trainer_alive.clone(), source })?;
    // In order, the tracks last: once reid is seen subscribed to tracks, everything it needs is declared.
    let target = Publisher::declare(s, k, TARGET, st).await?;
    let samples = Publisher::declare(s, k, SAMPLES, st).await?.with_producer(producer);
    let frames = Subscriber::declare(s, k, FRAMES, Delivery::All(FRAME_BUFFER), st).await?;
    let weights = Subscriber::declare(s, k, WEIGHTS, Delivery::KeepNewest(1), st).await?;
    let acks = Subscriber::declare(s, k, SAMPLES_ACK, Delivery::KeepNewest(16), st).await?;
    let tracks = Subscriber::declare(s, k, TRACKS, Delivery::All(32), st).await?;
    let io = Endpoints { frames, tracks, weights, acks, target, samples, trainer_alive };
    let (census_tx, mut census) = tokio::sync::mpsc::channel(2);
    let (resync_tx, mut resync) = tokio::sync::mpsc::channel(2);
    let mut l = ReidLoop {
        service,
        reid,
        options,
        io,
        outbox,
        producer,
        outbox_dropped: 0,
        presence: TrainerPresence::new(TRAINER_CENSUS_PERIOD),
        census_tx,
        resync_tx,
        buffer: BTreeMap::new(),
        writer: SnapshotWriter::spawn(options.snapshot_dir.clone()),
        last_snapshot: Instant::now(),
        last_seq: 0,
    };
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    let mut shutdown = service.shutdown.clone();
    tracing::info!(weights_version = l.reid.weights_version(), state = ?l.reid.state(), "reid running (pretrained weights until a trainer publishes)");
    // Each arm only receives; its handler runs after the other arms' futures are dropped.
    let result = loop {
        let step = tokio::select! {
            _ = shutdown.wait() => break Ok(()),
            a = l.io.acks.recv() => a.map(|a| l.on_ack(&a.msg)),
            t = trainers.recv_async() => {
                if let Ok(t) = t {
                    l.on_trainer_token(t.key_expr().as_str(), t.kind() == zenoh::sample::SampleKind::Put);
                }
                Ok(())
            }
            c = census.recv() => {
                if let Some(c) = c {
                    l.on_census(c);
                }
                Ok(())
            }
            w = resync.recv() => {
                if let Some(w) = w {
                    take_weights(l.reid, &w, &l.io.weights);
                }
                Ok(())
            }
            _ = tick.tick() => l.on_tick().await,
            f = l.io.frames.recv() => f.map(|f| l.on_frame(f.msg)),
            w = l.io.weights.recv() => w.map(|w| take_weights(l.reid, &w, &l.io.weights)),
            t = l.io.tracks.recv() => match t {
                Ok(t) => l.on_tracks(t).await,
                Err(e) => Err(e),
            },
        };
        if let Err(e) = step {
            break Err(ServiceError::from(e));
        }
    };
    l.writer.finish(l.reid.snapshot(k.robot(), l.last_seq));
    tracing::info!(unacknowledged_samples = l.outbox.unacknowledged(), "reid state saved");
    result
}

impl ReidLoop<'_> {
    /// The trainer acknowledged samples up to a sequence number.
    fn on_ack(&mut self, a: &rpf_proto::SamplesAck) {
        if a.producer == self.producer {
            self.outbox.ack(a.seq, Instant::now());
        }
    }

    /// A trainer's liveliness token came (`alive`) or went.
    fn on_trainer_token(&mut self, token: &str, alive: bool) {
        if alive {
            if self.presence.on_event(token, true) {
                self.trainer_appeared(token);
            }
        } else {
            self.presence.on_event(token, false);
            tracing::info!(trainer = %token, "trainer token gone; checking which trainers are alive");
        }
    }

    /// A census of the trainers alive came back (`None`: the query failed).
    fn on_census(&mut self, alive: Option<BTreeSet<String>>) {
        for token in self.presence.on_census(alive) {
            self.trainer_appeared(&token);
        }
        if !self.presence.reachable() {
            tracing::debug!(unacknowledged_samples = self.outbox.unacknowledged(), "no trainer reachable; samples wait in the outbox");
        }
    }

    /// Periodic: a trainer census when one is due, and samples due for resending.
    async fn on_tick(&mut self) -> Result<(), PubSubError> {
        if self.presence.census_due(Instant::now()) {
            let (session, key, tx) = (self.service.session.clone(), self.io.trainer_alive.clone(), self.census_tx.clone());
            tokio::spawn(async move {
                let _ = tx.send(trainer_census(&session, &key).await).await;
            });
        }
        self.snapshot_if_due();
        self.flush_samples().await
    }

    /// Offers a snapshot once `snapshot_interval` has passed since the last, after
    /// a frame and on the tick alike: a reid that is alive while no frames come
    /// (camera or tracker down) keeps its session current, so a kill after a long
    /// outage still continues it and its sample chain (a snapshot older than
    /// `snapshot_max_age_s` at start is taken for a past session).
    fn snapshot_if_due(&mut self) {
        let interval = self.options.snapshot_interval;
        if !interval.is_zero() && self.last_snapshot.elapsed() >= interval {
            self.writer.offer(self.reid.snapshot(self.service.keys.robot(), self.last_seq));
            self.last_snapshot = Instant::now();
        }
    }

    /// A frame waits for its tracks.
    fn on_frame(&mut self, frame: Frame) {
        self.buffer.insert(frame.seq, frame);
        while self.buffer.len() > FRAME_BUFFER {
            self.buffer.pop_first();
        }
    }

    /// Tracks: decide the newest (older queued ones are carried), answer, learn, snapshot.
    async fn on_tracks(&mut self, mut t: Received<Tracks>) -> Result<(), PubSubError> {
        let started = Instant::now();
        while let Some(newer) = self.io.tracks.try_recv() {
            self.publish_carried(&t).await?;
            self.buffer.remove(&t.msg.frame_seq);
            t = newer;
        }
        let seq = t.msg.frame_seq;
        let Some(frame) = self.frame_for(seq).await else {
            self.io.frames.counters().count_dropped(1);
            tracing::warn!(seq, "no frame for these tracks; the target carried from the tracker's ids");
            return self.publish_carried(&t).await;
        };
        let rgb = match rpf_imaging::encoding::frame_rgb(&frame) {
            Ok(rgb) => rgb,
            Err(e) => {
                self.io.frames.counters().count_decode_error();
                tracing::warn!(seq, reason = %rpf_runtime::ErrorChain(&e), "frame does not decode; the target carried from the tracker's ids");
                return self.publish_carried(&t).await;
            }
        };
        let view = RgbView { width: frame.width, height: frame.height, data: &rgb };
        let reid = &mut *self.reid;
        let result = tokio::task::block_in_place(|| reid.process(seq, view, &t.msg.tracks));
        // Journaled before the answer goes out: an answer that says "learned" is never lost to a kill.
        let learned = result.samples.is_some();
        if let Some(samples) = result.samples {
            self.outbox.push(samples);
        }
        self.io.target.put_with_seq(&result.state, seq, t.header.capture_ns).await?;
        self.last_seq = seq;
        if learned {
            self.flush_samples().await?;
        }
        if self.outbox.dropped() > self.outbox_dropped {
            self.io.samples.counters().count_dropped(self.outbox.dropped() - self.outbox_dropped);
            tracing::warn!(dropped = self.outbox.dropped(), bound = self.options.sample_buffer, "trainer unreachable; oldest samples dropped");
            self.outbox_dropped = self.outbox.dropped();
        }
        self.snapshot_if_due();
        self.service.stats.record_processing(started.elapsed());
        Ok(())
    }

    /// The frame these tracks were made from: buffered, or still in flight
    /// (published before the tracks, on another path). Older frames are dropped.
    async fn frame_for(&mut self, seq: u64) -> Option<Frame> {
        let mut frame = self.buffer.remove(&seq);
        if frame.is_none() {
            while let Ok(Some(f)) = self.io.frames.recv_timeout(FRAME_WAIT).await {
                let fseq = f.msg.seq;
                if fseq == seq {
                    frame = Some(f.msg);
                    break;
                }
                self.buffer.insert(fseq, f.msg);
                if fseq > seq {
                    break;
                }
            }
        }
        if frame.is_some() {
            self.buffer.retain(|s, _| *s > seq);
        }
        frame
    }

    /// Answers tracks reid will not decide (see the module doc).
    async fn publish_carried(&self, t: &Received<Tracks>) -> Result<(), PubSubError> {
        let state = self.reid.carry(t.msg.frame_seq, (t.msg.image_width, t.msg.image_height), &t.msg.tracks);
        self.io.target.put_with_seq(&state, t.msg.frame_seq, t.header.capture_ns).await
    }

    /// A trainer appeared (started, restarted, or its link is back): ask for its
    /// latest weights, and send it everything it has not acknowledged.
    fn trainer_appeared(&mut self, token: &str) {
        tracing::info!(trainer = %token, unacknowledged_samples = self.outbox.unacknowledged(), "trainer reachable; asking for its latest weights");
        self.outbox.rewind();
        let service = self.service;
        let (session, key, tx, counters) = (service.session.clone(), WEIGHTS.key(&service.keys), self.resync_tx.clone(), self.io.weights.counters_arc());
        tokio::spawn(async move {
            if let Ok(Some(w)) = query_latest::<ModelWeights>(&session, &key, Duration::from_secs(3), &counters).await {
                let _ = tx.send(w).await;
            }
        });
    }

    /// Publishes what the outbox has due, if a trainer is reachable (its
    /// liveliness token is seen, and something subscribes to the samples).
    async fn flush_samples(&mut self) -> Result<(), PubSubError> {
        if self.outbox.unacknowledged() == 0 {
            return Ok(());
        }
        let reachable = self.presence.reachable() && self.io.samples.has_subscribers().await?;
        // `Qos::Acknowledged`: a put does not wait for a slow link; what it drops goes again at the outbox's resend.
        for m in self.outbox.due(Instant::now(), reachable) {
            self.io.samples.put_with_seq(&m, m.frame_seq, rpf_proto::now_ns()).await?;
        }
        Ok(())
    }
}

/// The sample outbox and the producer id its chain goes under: the journaled
/// chain of the session this reid continues, or a new one under this process's
/// instance id. Either way journaled from here on.
fn open_outbox(options: &ServiceOptions, instance: u64) -> (SampleOutbox, u64) {
    let dir = &options.snapshot_dir;
    let recovered = if options.continue_samples {
        OutboxJournal::recover(dir, options.sample_buffer).unwrap_or_else(|e| {
            tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "sample outbox journal not readable; starting a new sample chain");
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
        Err(e) => {
            tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "sample outbox not journaled: a killed reid loses what the trainer has not acknowledged")
        }
    }
    (outbox, producer)
}

/// How often to look for a trainer while none is seen.
const TRAINER_CENSUS_PERIOD: Duration = Duration::from_secs(2);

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
