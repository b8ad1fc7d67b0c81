//! The training worker: a dedicated OS thread (never a tokio worker) that takes
//! samples as they arrive, journals them to disk at once, steps as fast as it
//! can, publishes weights at most every `publish_interval_ms`, journals L and
//! checkpoints. The service side only hands samples over a bounded channel
//! (full: counted and dropped) and picks up the newest weights, status and
//! what is durable (which it then acknowledges), so reid never waits for training.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rpf_proto::weights_signature::WeightsSigner;
use rpf_proto::{LossTerms, ModelWeights, TrainerStatus, TrainingSamples};
use tokio::sync::watch;

use crate::checkpoint::{CheckpointError, Resume, StateStore};
use crate::online_trainer::OnlineTrainer;

#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub publish_interval: Duration,
    pub checkpoint_interval: Duration,
    pub journal_flush: Duration,
    pub status_interval: Duration,
    /// Learning frames waiting for the worker before new ones are dropped.
    pub queue: usize,
    /// Signs every version that goes out (`[trainer] weights_signing_key`).
    pub signer: Option<Arc<WeightsSigner>>,
}

/// `w`, signed when there is a signer.
fn signed(mut w: ModelWeights, signer: &Option<Arc<WeightsSigner>>) -> Arc<ModelWeights> {
    if let Some(s) = signer {
        s.sign(&mut w);
    }
    Arc::new(w)
}

pub struct Worker {
    tx: Option<SyncSender<(u64, TrainingSamples)>>,
    pub weights: watch::Receiver<Option<Arc<ModelWeights>>>,
    /// The last samples message on disk per reid instance (producer → `seq`):
    /// what may be acknowledged. Starts with what a restart recovered.
    pub durable: watch::Receiver<BTreeMap<u64, u64>>,
    pub status: watch::Receiver<TrainerStatus>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    handle: Option<JoinHandle<Result<(), CheckpointError>>>,
}

impl Worker {
    /// Starts the thread. If the trainer resumed weights (version > 0) they are published at once.
    pub fn spawn(mut trainer: OnlineTrainer, mut store: StateStore, resume: Resume, config: WorkerConfig) -> Worker {
        let (tx, rx) = mpsc::sync_channel::<(u64, TrainingSamples)>(config.queue);
        let initial = (trainer.version() > 0).then(|| signed(trainer.current_weights(), &config.signer));
        let (durable_tx, durable) = watch::channel(trainer.sample_chains().clone());
        let (weights_tx, weights) = watch::channel(initial);
        let (status_tx, status) = watch::channel(TrainerStatus::default());
        let stop = Arc::new(AtomicBool::new(false));
        let stop_flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("rpf-trainer-worker".into())
            .spawn(move || {
                let device = format!("{:?}", trainer.device()).to_lowercase();
                let resumed = resume.describe();
                let mut last_publish = Instant::now();
                let mut last_checkpoint = Instant::now();
                let mut last_status = Instant::now() - config.status_interval;
                let mut unpublished = false;
                let mut step_times: Vec<Instant> = Vec::new();
                // Takes a samples message and journals it; durable at the next flush.
                let take = |trainer: &mut OnlineTrainer, store: &mut StateStore, (producer, msg): (u64, TrainingSamples)| {
                    let kept = trainer.take_samples(producer, &msg);
                    store.journal_samples(producer, msg.seq, &kept)
                };
                // The next weights version, on disk before it goes out: a trainer killed right
                // after publishing resumes above it and never hands reid a second, different
                // set of weights under a number reid has already applied.
                let publish = |trainer: &mut OnlineTrainer, store: &mut StateStore| -> Result<(), CheckpointError> {
                    let w = trainer.export_weights();
                    store.journal(trainer, Some(w.version))?;
                    store.flush()?;
                    tracing::info!(version = w.version, steps = trainer.steps(), "publishing weights");
                    let _ = weights_tx.send(Some(signed(w, &config.signer)));
                    Ok(())
                };
                while !stop_flag.load(Ordering::Relaxed) {
                    let mut got = 0;
                    while let Ok(m) = rx.try_recv() {
                        take(&mut trainer, &mut store, m)?;
                        got += 1;
                    }
                    if got > 0 {
                        // On disk before the step: acknowledged samples survive any crash after this.
                        store.flush()?;
                        let _ = durable_tx.send(trainer.sample_chains().clone());
                    }
                    let stepped = trainer.step().is_some();
                    if stepped {
                        unpublished = true;
                        step_times.push(Instant::now());
                    } else if got == 0 {
                        match rx.recv_timeout(Duration::from_millis(50)) {
                            Ok(m) => {
                                take(&mut trainer, &mut store, m)?;
                                store.flush()?;
                                let _ = durable_tx.send(trainer.sample_chains().clone());
                            }
                            Err(RecvTimeoutError::Timeout) => {}
                            Err(RecvTimeoutError::Disconnected) => break,
                        }
                    }
                    if unpublished && last_publish.elapsed() >= config.publish_interval {
                        publish(&mut trainer, &mut store)?;
                        last_publish = Instant::now();
                        unpublished = false;
                    } else {
                        store.journal(&mut trainer, None)?;
                    }
                    if store.since_flush() >= config.journal_flush {
                        store.flush()?;
                    }
                    if last_checkpoint.elapsed() >= config.checkpoint_interval {
                        store.checkpoint(&mut trainer)?;
                        last_checkpoint = Instant::now();
                    }
                    if last_status.elapsed() >= config.status_interval {
                        step_times.retain(|t| t.elapsed() < Duration::from_secs(10));
                        let window = step_times.first().map_or(0.0, |t| t.elapsed().as_secs_f32()).max(1e-3);
                        let last = trainer.last_step().unwrap_or_default();
                        let _ = status_tx.send(TrainerStatus {
                            weights_version: trainer.version(),
                            steps: trainer.steps(),
                            steps_per_s: if step_times.len() > 1 { (step_times.len() - 1) as f32 / window } else { 0.0 },
                            loss: LossTerms { total: last.total, ce_global: last.ce_global, ce_parts: last.ce_parts, triplet: last.triplet },
                            memory: trainer.memory.fill(),
                            keyframe_acceptance: trainer.keyframes.acceptance_rate(),
                            device: device.clone(),
                            long_term_digest: trainer.memory.long.digest(),
                            resumed_from: resumed.clone(),
                        });
                        last_status = Instant::now();
                    }
                }
                // Shutdown: the last weights out, everything on disk.
                if unpublished {
                    publish(&mut trainer, &mut store)?;
                }
                store.checkpoint(&mut trainer)?;
                tracing::info!(checkpoint = store.seq(), steps = trainer.steps(), "trainer state saved");
                Ok(())
            })
            .expect("spawning the trainer worker thread");
        Worker { tx: Some(tx), weights, durable, status, stop, dropped: Arc::new(AtomicU64::new(0)), handle: Some(handle) }
    }

    /// Hands reid `producer`'s samples to the worker without waiting; false (and counted) when its queue is full.
    pub fn offer(&self, producer: u64, samples: TrainingSamples) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send((producer, samples)) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    pub fn is_running(&self) -> bool {
        self.handle.as_ref().is_some_and(|h| !h.is_finished())
    }

    /// Stops the thread after its current step and waits for the final checkpoint.
    pub fn stop(mut self) -> Result<(), CheckpointError> {
        self.stop.store(true, Ordering::Relaxed);
        self.tx.take();
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(CheckpointError::WorkerPanicked),
            None => Ok(()),
        }
    }
}
