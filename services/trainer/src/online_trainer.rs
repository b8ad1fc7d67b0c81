//! Online fine-tuning of the extractor (docs/architecture.md §2, step 5): samples in,
//! training steps on batches from S ∪ L, trainable tensors out.
//!
//! Stages before `trainable_from` are frozen and run in eval mode (their
//! BatchNorm statistics never change), so their output for a sample never
//! changes either: it is computed once when the sample arrives and cached for
//! as long as the sample is in a memory. A step then runs only the trainable
//! stages — the same result as the full network, for a fraction of the work.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use rpf_model::part_features::{part_masks, pooled_parts, PartPooling};
use rpf_model::{channels_last, preprocess, weights, Extractor, ModelError, ModelSpec};
use rpf_proto::{ModelWeights, NamedTensor, Orientation, TrainingSamples};
use tch::{nn, Device, Kind, Tensor};

use crate::consolidation::{mir, MemoryOp, Strategy};
use crate::keyframe_selection::KeyframeSelector;
use crate::losses::{loss_terms, Heads, LossInput, LossTerms};
use crate::memory_manager::MemoryManager;
use crate::sample::Sample;
use crate::sgd::Sgd;
use crate::TrainerConfig;

#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("config: {0}")]
    Config(String),
    #[error("state: {0}")]
    State(String),
    #[error("state: weights")]
    Weights(#[from] rpf_model::weights::WeightsError),
    #[error("state: long-term memory")]
    Replay(#[from] crate::consolidation::ReplayError),
}

/// The loss terms of one step (batch means).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepReport {
    pub total: f32,
    pub ce_global: f32,
    pub ce_parts: f32,
    pub triplet: f32,
    pub batch: usize,
    pub keyframes_checked: usize,
    pub keyframes_accepted: usize,
}

/// Everything a checkpoint holds.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct TrainerState {
    pub architecture: String,
    pub version: u64,
    pub steps: u64,
    pub next_sample_id: u64,
    pub last_step_loss: Option<f32>,
    pub keyframes_evaluated: u64,
    pub keyframes_accepted: u64,
    /// Extractor tensors from the first trainable stage on, the heads ("heads.…")
    /// and the momentum buffers ("momentum.…").
    pub tensors: Vec<NamedTensor>,
    /// The long-term memory, as ops that rebuild it from empty.
    pub long_term: Vec<MemoryOp>,
    /// The short-term memory S, oldest first per buffer.
    pub short_term: Vec<Sample>,
    /// The last samples message taken per reid instance: (producer, its `seq`).
    pub sample_chains: Vec<(u64, u64)>,
}

pub struct OnlineTrainer {
    config: TrainerConfig,
    /// Patch width and height the extractor takes.
    patch: (usize, usize),
    /// How part features weigh the feature map's columns (reid's, so losses see what its classifiers see).
    part_pooling: PartPooling,
    strategy: Strategy,
    extractor: Extractor,
    first_trainable: usize,
    heads_vs: nn::VarStore,
    heads: Heads,
    sgd: Sgd,
    pub memory: MemoryManager,
    pub keyframes: KeyframeSelector,
    /// Output of the frozen stages per sample id.
    frozen: HashMap<u64, Tensor>,
    device: Device,
    /// The kind the trainable stages compute in (`[trainer] precision`).
    compute_kind: Kind,
    steps: u64,
    version: u64,
    next_sample_id: u64,
    last: Option<StepReport>,
    /// The last samples message taken per reid instance (producer → `seq`).
    chains: std::collections::BTreeMap<u64, u64>,
}

impl OnlineTrainer {
    /// A trainer of the extractor `model` describes (backbone, pretrained
    /// weights, patch size: the reid service's own `[reid]` section).
    pub fn new(config: &TrainerConfig, model: &ModelSpec, device: Device) -> Result<OnlineTrainer, TrainerError> {
        let backbone = model.backbone;
        let strategy = config.memory;
        tch::manual_seed(config.seed as i64);
        let mut extractor = Extractor::new(backbone, device);
        extractor.load(Path::new(&model.weights))?;
        if device == Device::Cpu {
            extractor.use_channels_last();
        }
        let first_trainable = extractor.stage_index(&config.trainable_from).ok_or_else(|| {
            TrainerError::Config(format!("trainable_from = {:?} is not a stage of {backbone} ({:?})", config.trainable_from, extractor.stages()))
        })?;
        let heads_vs = nn::VarStore::new(device);
        let heads = Heads::new(&heads_vs.root(), extractor.global_dim(), extractor.channels());
        let vars = extractor.vs.variables();
        let mut params: Vec<(String, Tensor)> = extractor
            .variables_from(&config.trainable_from)
            .into_iter()
            .filter(|n| vars[n].requires_grad())
            .map(|n| (n.clone(), vars[&n].shallow_clone()))
            .collect();
        // Frozen stages take no gradient at all.
        for (n, v) in &vars {
            if !params.iter().any(|(p, _)| p == n) {
                let _ = v.shallow_clone().set_requires_grad(false);
            }
        }
        let mut head_vars: Vec<(String, Tensor)> = heads_vs.variables().into_iter().map(|(n, t)| (format!("heads.{n}"), t)).collect();
        head_vars.sort_by(|a, b| a.0.cmp(&b.0));
        params.extend(head_vars);
        let sgd = Sgd::new(params, config.learning_rate, config.momentum);
        Ok(OnlineTrainer {
            strategy,
            memory: MemoryManager::new(config.short_term_size, config.long_term_size, strategy, config.batch_size, config.seed),
            keyframes: KeyframeSelector::new(config.delta_l),
            config: config.clone(),
            patch: (model.patch_width as usize, model.patch_height as usize),
            part_pooling: model.part_pooling,
            extractor,
            first_trainable,
            heads_vs,
            heads,
            sgd,
            frozen: HashMap::new(),
            device,
            compute_kind: config.precision.compute_kind(device),
            steps: 0,
            version: 0,
            next_sample_id: 0,
            last: None,
            chains: Default::default(),
        })
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    /// Continues version numbering above `v` (e.g. the last version published before a restart).
    pub fn ensure_version_above(&mut self, v: u64) {
        self.version = self.version.max(v);
    }

    /// Continues step counting from `n` (the count journaled before a restart).
    pub fn ensure_steps_at_least(&mut self, n: u64) {
        self.steps = self.steps.max(n);
    }

    pub fn last_step(&self) -> Option<StepReport> {
        self.last
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// The kind the trainable stages compute in.
    pub fn compute_kind(&self) -> Kind {
        self.compute_kind
    }

    pub fn extractor(&self) -> &Extractor {
        &self.extractor
    }

    pub fn strategy(&self) -> Strategy {
        self.strategy
    }

    /// Takes one learning frame's samples from reid; returns them as kept, with the ids given to them.
    pub fn add_samples(&mut self, msg: &TrainingSamples) -> Vec<Arc<Sample>> {
        let mut kept = Vec::with_capacity(msg.samples.len());
        for s in &msg.samples {
            let (w, h) = (s.patch.width as usize, s.patch.height as usize);
            if s.patch.rgb.len() != w * h * 3 || (w, h) != self.patch {
                tracing::warn!(sample = s.sample_id, w, h, "patch of the wrong size dropped");
                continue;
            }
            let id = self.next_sample_id;
            self.next_sample_id += 1;
            let sample = Sample::from_wire(id, s);
            self.memory.add(sample.clone());
            kept.push(sample);
        }
        kept
    }

    /// [`OnlineTrainer::add_samples`] for message `msg.seq` of reid `producer`,
    /// remembering it as the last of that reid's chain.
    pub fn take_samples(&mut self, producer: u64, msg: &TrainingSamples) -> Vec<Arc<Sample>> {
        let kept = self.add_samples(msg);
        let last = self.chains.entry(producer).or_insert(msg.seq);
        *last = (*last).max(msg.seq);
        kept
    }

    /// The last samples message taken per reid instance (producer → `seq`).
    pub fn sample_chains(&self) -> &std::collections::BTreeMap<u64, u64> {
        &self.chains
    }

    /// Replays a journaled samples message: its samples back into S (L and the
    /// keyframe queue have records of their own), the chain and the id counter moved on.
    pub fn replay_samples(&mut self, producer: u64, seq: u64, samples: &[Sample]) {
        for s in samples {
            self.next_sample_id = self.next_sample_id.max(s.id + 1);
            self.memory.restore_short(Arc::new(s.clone()));
        }
        let last = self.chains.entry(producer).or_insert(seq);
        *last = (*last).max(seq);
    }

    /// Adds an already-built sample (tests, evaluation), giving it the next id.
    pub fn add_sample(&mut self, mut sample: Sample) -> u64 {
        sample.id = self.next_sample_id;
        self.next_sample_id += 1;
        self.memory.add(Arc::new(sample));
        self.next_sample_id - 1
    }

    /// Frozen-stage outputs of `samples` `[B, C, H, W]`, computing the missing ones.
    fn frozen_inputs(&mut self, samples: &[Arc<Sample>]) -> Tensor {
        let missing: Vec<&Arc<Sample>> = samples.iter().filter(|s| !self.frozen.contains_key(&s.id)).collect();
        if !missing.is_empty() {
            let (w, h) = self.patch;
            for chunk in missing.chunks(32) {
                let patches: Vec<&[u8]> = chunk.iter().map(|s| s.rgb.as_slice()).collect();
                let x = preprocess::batch(&patches, w, h, self.device);
                let x = if self.device == Device::Cpu { channels_last(&x) } else { x };
                let y = tch::no_grad(|| self.extractor.forward_stages(&x, 0, self.first_trainable, false));
                for (i, s) in chunk.iter().enumerate() {
                    self.frozen.insert(s.id, y.get(i as i64).copy());
                }
            }
        }
        let parts: Vec<Tensor> = samples.iter().map(|s| self.frozen[&s.id].shallow_clone()).collect();
        let x = Tensor::stack(&parts, 0);
        if self.device == Device::Cpu {
            channels_last(&x)
        } else {
            x
        }
    }

    /// The trainable stages on cached frozen outputs → (global, parts, visible).
    fn forward(&self, frozen: &Tensor, samples: &[Arc<Sample>], train: bool) -> (Tensor, Tensor, Tensor) {
        // The trainable stages compute in `compute_kind` (bf16 products on fp32 weights
        // where `[trainer] precision` asks for it); heads and losses take the map as fp32.
        let x = frozen.to_kind(self.compute_kind);
        let fmap = self.extractor.forward_stages(&x, self.first_trainable, self.extractor.stages().len(), train).to_kind(Kind::Float);
        let global = self.extractor.global(&fmap, train);
        let parts: Vec<_> = samples.iter().map(|s| s.parts).collect();
        let orientations: Vec<_> = samples.iter().map(|s| s.orientation).collect();
        let (w, v) = part_masks(&parts, &orientations, fmap.size()[2], self.device);
        (global, pooled_parts(&fmap, &w, &v, self.part_pooling), v)
    }

    fn labels(&self, samples: &[Arc<Sample>]) -> (Tensor, Tensor) {
        let labels: Vec<i64> = samples.iter().map(|s| s.is_target() as i64).collect();
        let back: Vec<f32> = samples.iter().map(|s| (s.orientation == Orientation::Back) as u8 as f32).collect();
        (Tensor::from_slice(&labels).to_device(self.device), Tensor::from_slice(&back).to_device(self.device))
    }

    /// The loss terms of `samples` through the trainable stages (train or eval
    /// mode), with their global embeddings.
    fn losses(&mut self, samples: &[Arc<Sample>], train: bool) -> (LossTerms, Tensor) {
        let frozen = self.frozen_inputs(samples);
        let (labels, back) = self.labels(samples);
        let (global, parts, visible) = self.forward(&frozen, samples, train);
        let input = LossInput { global: &global, parts: &parts, visible: &visible, labels: &labels, back: &back };
        (loss_terms(&self.heads, &input, self.config.label_smoothing, self.config.triplet_margin), global)
    }

    /// Per-sample losses of `samples` (no gradient, eval mode).
    pub fn sample_losses(&mut self, samples: &[Arc<Sample>]) -> Vec<f32> {
        tch::no_grad(|| {
            let (terms, _) = self.losses(samples, false);
            Vec::<f32>::try_from(terms.per_sample().to_kind(Kind::Float).to_device(Device::Cpu)).expect("losses")
        })
    }

    /// One SGD step on `samples` that [`Self::restore_parameters`] undoes
    /// (MIR's virtual step): returns the parameters from before it.
    pub(crate) fn virtual_step(&mut self, samples: &[Arc<Sample>]) -> Vec<Tensor> {
        let saved = self.sgd.save_parameters();
        let (terms, _) = self.losses(samples, false);
        self.sgd.zero_grad();
        terms.total().backward();
        self.sgd.virtual_step();
        self.sgd.zero_grad();
        saved
    }

    pub(crate) fn restore_parameters(&mut self, saved: &[Tensor]) {
        self.sgd.restore_parameters(saved);
    }

    /// One training step; `None` when the memories cannot make a batch yet.
    pub fn step(&mut self) -> Option<StepReport> {
        let _span = tracing::debug_span!("train_step", step = self.steps).entered();
        let batch = match self.strategy {
            Strategy::Mir => mir::batch(self, self.config.batch_size)?,
            _ => self.memory.draw_batch(self.config.batch_size)?,
        };
        let samples = &batch.samples;
        let (terms, global) = self.losses(samples, true);
        let total = terms.total();
        // Keyframe decisions: these losses are under the weights of right after the last step.
        let per_sample: Vec<f32> = Vec::try_from(terms.per_sample().detach().to_device(Device::Cpu)).expect("losses");
        let emb = global.detach();
        let emb = (&emb / emb.norm_scalaropt_dim(2, [1i64].as_slice(), true).clamp_min(1e-12)).to_device(Device::Cpu);
        let emb: Vec<Vec<f32>> = Vec::try_from(emb).expect("embeddings");
        let mut accepted = 0;
        for &i in &batch.pending {
            let keep = self.keyframes.is_keyframe(per_sample[i]);
            accepted += keep as usize;
            self.memory.decide(&samples[i], keep, Some(emb[i].clone()));
        }
        for (s, e) in samples.iter().zip(&emb) {
            self.memory.long.set_embedding(s.id, e);
        }
        self.sgd.zero_grad();
        total.backward();
        self.sgd.step();
        let mean = |t: &Tensor| t.mean(Kind::Float).double_value(&[]) as f32;
        let n_anchors = terms.anchors.sum(Kind::Float).double_value(&[]).max(1.0) as f32;
        let report = StepReport {
            total: total.double_value(&[]) as f32,
            ce_global: mean(&terms.ce_global),
            ce_parts: mean(&terms.ce_parts),
            triplet: terms.triplet.sum(Kind::Float).double_value(&[]) as f32 / n_anchors,
            batch: samples.len(),
            keyframes_checked: batch.pending.len(),
            keyframes_accepted: accepted,
        };
        self.keyframes.record_step(report.total);
        self.steps += 1;
        self.last = Some(report);
        let live = self.memory.live_ids();
        self.frozen.retain(|id, _| live.contains(id));
        Some(report)
    }

    /// The trainable tensors as the next weights version.
    pub fn export_weights(&mut self) -> ModelWeights {
        self.version += 1;
        weights::export(&self.extractor, &self.config.trainable_from, self.version)
    }

    /// The trainable tensors without a new version (what a checkpoint or a late subscriber gets).
    pub fn current_weights(&self) -> ModelWeights {
        weights::export(&self.extractor, &self.config.trainable_from, self.version)
    }

    pub fn state(&self) -> TrainerState {
        let mut tensors = self.current_weights().tensors;
        let mut heads: Vec<_> = self.heads_vs.variables().into_iter().collect();
        heads.sort_by(|a, b| a.0.cmp(&b.0));
        tensors.extend(heads.iter().map(|(n, t)| weights::to_named(&format!("heads.{n}"), t)));
        tensors.extend(self.sgd.state().iter().map(|(n, t)| weights::to_named(&format!("momentum.{n}"), t)));
        TrainerState {
            architecture: self.extractor.architecture.name().into(),
            version: self.version,
            steps: self.steps,
            next_sample_id: self.next_sample_id,
            last_step_loss: self.keyframes.last_step_loss(),
            keyframes_evaluated: self.keyframes.evaluated,
            keyframes_accepted: self.keyframes.accepted,
            tensors,
            long_term: self.memory.long.snapshot(),
            short_term: self.memory.short_iter().map(|s| (**s).clone()).collect(),
            sample_chains: self.chains.iter().map(|(p, s)| (*p, *s)).collect(),
        }
    }

    /// Restores a checkpoint's state (weights, heads, momentum, counters, L).
    pub fn restore(&mut self, state: &TrainerState) -> Result<(), TrainerError> {
        let err = |e: String| TrainerError::State(e);
        if state.architecture != self.extractor.architecture.name() {
            return Err(err(format!("checkpoint is for {}, the trainer runs {}", state.architecture, self.extractor.architecture.name())));
        }
        let (mut ext, mut heads, mut momentum) = (Vec::new(), Vec::new(), Vec::new());
        for t in &state.tensors {
            if let Some(n) = t.name.strip_prefix("heads.") {
                heads.push((n.to_string(), t));
            } else if let Some(n) = t.name.strip_prefix("momentum.") {
                momentum.push((n.to_string(), weights::from_named(t)?.to_device(self.device)));
            } else {
                ext.push(t.clone());
            }
        }
        let mut w = ModelWeights { version: state.version, architecture: state.architecture.clone(), tensors: ext, checksum: 0, signer: 0, signature: vec![] };
        w.checksum = w.compute_checksum();
        weights::apply(&mut self.extractor, &w)?;
        let head_vars = self.heads_vs.variables();
        tch::no_grad(|| -> Result<(), TrainerError> {
            for (n, t) in heads {
                let var = head_vars.get(&n).ok_or_else(|| err(format!("unknown head tensor {n}")))?;
                var.shallow_clone().copy_(&weights::from_named(t)?.to_device(self.device));
            }
            Ok(())
        })?;
        self.sgd.restore_state(&momentum);
        self.version = state.version;
        self.steps = state.steps;
        self.next_sample_id = state.next_sample_id;
        self.keyframes.evaluated = state.keyframes_evaluated;
        self.keyframes.accepted = state.keyframes_accepted;
        if let Some(l) = state.last_step_loss {
            self.keyframes.record_step(l);
        }
        let mut long = crate::consolidation::LongTermMemory::new(self.strategy, self.config.long_term_size, self.config.seed ^ state.steps);
        for op in &state.long_term {
            long.replay(op)?;
        }
        self.memory.long = long;
        self.memory.clear_short();
        for s in &state.short_term {
            self.next_sample_id = self.next_sample_id.max(s.id + 1);
            self.memory.restore_short(Arc::new(s.clone()));
        }
        self.chains = state.sample_chains.iter().copied().collect();
        Ok(())
    }

    /// Replays journaled changes of L on top of a restored state; also
    /// moves the sample-id counter past every id seen.
    pub fn replay(&mut self, op: &MemoryOp) -> Result<(), TrainerError> {
        if let MemoryOp::Push { sample, .. } | MemoryOp::Set { sample, .. } = op {
            self.next_sample_id = self.next_sample_id.max(sample.id + 1);
        }
        Ok(self.memory.long.replay(op)?)
    }

    /// Changes of L since the last call, for the journal.
    pub fn take_memory_log(&mut self) -> Vec<MemoryOp> {
        self.memory.long.take_log()
    }
}
