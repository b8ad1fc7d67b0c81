//! One frame of RPF-ReID: patches of every track → one batch through the
//! extractor → part features → part classifiers → lifecycle; on learning frames
//! the short-term memory and the classifiers are updated and the labelled
//! samples returned for the trainer. Weights from the trainer are applied
//! between frames.

use std::path::Path;

use rpf_proto::weights_signature::WeightsVerifier;
use rpf_proto::{LifecycleState, ModelWeights, Patch, SampleLabel, TargetState, Track, TrackScore, TrainingSample, TrainingSamples};
use tch::Device;

use crate::anchor::{Anchor, Verdict};
use crate::classifier::PartClassifiers;
use crate::coasting::Coasting;
use crate::lifecycle::{Lifecycle, LifecycleParams, Observation};
use crate::model::onnx_frame_path::{patched_model, read_graph, split_model, ConvGraph, FramePathError, OnnxFramePath};
use crate::model::{preprocess, Extractor, ModelError};
use crate::part_features::{part_features, PartFeatures, PartPooling};
use crate::patch::{crop_resize, RgbView};
use crate::short_term_memory::{MemorySample, ShortTermMemory};
use crate::snapshot::ReidSnapshot;
use crate::target_selection::InitialTarget;
use crate::witness::{Testimony, Witness};
use crate::ReidConfig;

#[derive(Debug, thiserror::Error)]
pub enum ReidError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    FramePath(#[from] FramePathError),
    #[error("config: {0}")]
    Config(String),
    #[error("weights version {version} rejected")]
    Weights {
        version: u64,
        #[source]
        why: WeightsRejected,
    },
}

/// Why reid did not take a weights version (what it uses stays as it was).
#[derive(Debug, thiserror::Error)]
pub enum WeightsRejected {
    #[error("not newer than the version in use ({newest})")]
    NotNewer { newest: u64 },
    #[error(transparent)]
    Signature(#[from] rpf_proto::weights_signature::SignatureError),
    #[error(transparent)]
    Weights(#[from] crate::model::weights::WeightsError),
    #[error("the ONNX Runtime frame path")]
    FramePath(#[from] FramePathError),
    #[error("starting the frame path's build thread")]
    BuildThread(#[source] std::io::Error),
    #[error("the snapshot's weights did not build")]
    SnapshotDidNotBuild,
}

/// What one frame produced.
#[derive(Debug, Clone)]
pub struct FrameResult {
    pub state: TargetState,
    /// Labelled samples for the trainer (learning frames only).
    pub samples: Option<TrainingSamples>,
}

pub struct TargetReid {
    config: ReidConfig,
    extractor: Extractor,
    weights_version: u64,
    memory: ShortTermMemory,
    classifiers: PartClassifiers,
    lifecycle: Lifecycle,
    initial: InitialTarget,
    next_sample_id: u64,
    /// The target's confidence in the last decided frame (what a carried frame reports).
    last_confidence: f32,
    /// The target's box through a short gap in the tracker's output (`[reid] coast_frames`, rpf's rule).
    coasting: Coasting,
    /// The ONNX Runtime frame path, its graph, and a session being built for new weights.
    onnx: Option<OnnxFramePath>,
    onnx_graph: Option<std::sync::Arc<ConvGraph>>,
    /// Weights whose session is being built, with the build's outcome to come.
    pending: Option<PendingRebuild>,
    /// The trainer weights in use (kept for the snapshot).
    applied: Option<std::sync::Arc<ModelWeights>>,
    /// The pretrained anchor (`[reid] pretrained_anchor`), with its own frame path.
    anchor: Option<AnchorPath>,
    /// The re-identification witness (`[reid] witness`, rpf's rule only).
    witness: Option<Witness>,
    /// The trainer's public key (`[reid] weights_verify_key`): weights without its
    /// signature are refused, however they came (topic, query, snapshot).
    verifier: Option<WeightsVerifier>,
    /// The ONNX Runtime frame path cut before the trainable stages (`None`: the whole graph).
    cut: Option<CutPath>,
    /// Head outputs of the last [`TargetReid::frame_features`] call's tracks, for `decide`.
    frame_heads: Vec<Head>,
    /// The chosen box's whole-body feature (pretrained where there is one), for
    /// [`crate::lock_on_split`]; set when the target is chosen.
    lock_on_reference: Option<Vec<f32>>,
}

/// The stage the frame path is cut before: the trainer's first trainable stage
/// (`[trainer] trainable_from`'s default). Weights that change an earlier stage
/// end the cut, since the heads would be stale, and reid goes back to the whole graph.
pub const CUT_STAGE: &str = "conv3";

/// The output of the frozen stages for one patch (`[C, H, W]` floats), computed once.
type Head = std::sync::Arc<Vec<f32>>;

/// The frame path on ONNX Runtime cut before [`CUT_STAGE`]: the frozen stages
/// (head) run once per patch, the learned ones (tail) with the weights in use.
/// A new weight version then costs a tail session and the memory's tails on
/// their cached heads, not a whole session and every memory patch again
/// (README, "Adopting a version from cached frozen stages"). The two parts
/// compute the whole graph's feature map to the bit.
struct CutPath {
    head: OnnxFramePath,
    /// The head's model, and its twin for the builder thread (heads of memory samples
    /// that have none), made by the first build that needs it: reid starts no slower.
    head_model: std::sync::Arc<Vec<u8>>,
    builder_head: std::sync::Arc<std::sync::Mutex<Option<OnnxFramePath>>>,
    tail: OnnxFramePath,
    /// The pretrained tail (the anchor's features from the same heads), made by the
    /// first weight version's build: before it, the frame path is the pretrained one.
    pretrained_tail: Option<OnnxFramePath>,
    /// Its model, cut at start from the pretrained graph, where the anchor runs.
    pretrained_tail_model: Option<std::sync::Arc<Vec<u8>>>,
    /// The boundary tensor's name: the tail's input (each version's tail is cut from the patched whole model).
    boundary: String,
    /// The boundary tensor's dims after the batch.
    dims: Vec<i64>,
    /// Heads of the memory's samples, by sample id.
    heads: std::collections::HashMap<u64, Head>,
}

impl CutPath {
    /// The cut of the whole model `bytes` (patched with the pretrained weights), or why not.
    fn new(path: &Path, bytes: &[u8], threads: usize, patch: (usize, usize), anchor: bool) -> Result<CutPath, FramePathError> {
        // The boundary's dims, from the head on one blank patch (the head needs no declared
        // output shape; the tail's input shape is what ONNX Runtime plans with).
        let probe = split_model(path, bytes, CUT_STAGE, None)?;
        let mut head = OnnxFramePath::part_from_bytes(path, &probe.head, threads, "images")?;
        let blank = vec![0u8; patch.0 * patch.1 * 3];
        let out = head.featuremap(&preprocess::batch(&[blank.as_slice()], patch.0, patch.1, Device::Cpu))?;
        let dims = out.size()[1..].to_vec();
        let split = split_model(path, bytes, CUT_STAGE, Some(&dims))?;
        let tail = OnnxFramePath::part_from_bytes(path, &split.tail, threads, &split.boundary)?;
        Ok(CutPath {
            head,
            head_model: std::sync::Arc::new(probe.head),
            builder_head: Default::default(),
            pretrained_tail: None,
            pretrained_tail_model: anchor.then(|| std::sync::Arc::new(split.tail.clone())),
            tail,
            boundary: split.boundary,
            dims,
            heads: Default::default(),
        })
    }

    /// Heads of normalised images `[B, 3, H, W]`, one per image.
    fn heads_of(head: &mut OnnxFramePath, x: &tch::Tensor) -> Result<Vec<Head>, FramePathError> {
        let h = head.featuremap(x)?;
        let n = h.size()[0];
        (0..n).map(|i| Ok(std::sync::Arc::new(Vec::<f32>::try_from(h.get(i).flatten(0, -1))?))).collect()
    }
}

/// The batch `[B, C, H, W]` of some heads (`dims`: C, H, W).
fn heads_batch(dims: &[i64], heads: &[&Head]) -> tch::Tensor {
    let data: Vec<f32> = heads.iter().flat_map(|h| h.iter().copied()).collect();
    let mut shape = vec![heads.len() as i64];
    shape.extend_from_slice(dims);
    tch::Tensor::from_slice(&data).view(shape.as_slice())
}

/// The anchor's classifiers and the pretrained extractor that feeds them once
/// the trainer's weights are in use (before, the frame path is the pretrained one).
struct AnchorPath {
    anchor: Anchor,
    pretrained: PretrainedPath,
}

/// The pretrained extractor on the frame path's engine.
/// Weights whose frame-path session is being built, and where the build's outcome will come.
type PendingRebuild = (std::sync::Arc<ModelWeights>, std::sync::mpsc::Receiver<Result<Rebuilt, FramePathError>>);

#[allow(clippy::large_enum_variant)] // one per reid, built once
enum PretrainedPath {
    Onnx(OnnxFramePath),
    Libtorch(Extractor),
}

/// The feature map of a preprocessed batch on libtorch (channels-last on the CPU).
fn libtorch_featuremap(extractor: &Extractor, x: &tch::Tensor) -> tch::Tensor {
    let x = if x.device() == Device::Cpu { crate::model::channels_last(x) } else { x.shallow_clone() };
    tch::no_grad(|| extractor.featuremap(&x, false))
}

/// Part features from a batch's feature map, one per (parts, orientation).
fn part_features_of(fmap: &tch::Tensor, tracks: &[(rpf_proto::BodyParts, rpf_proto::Orientation)], pooling: PartPooling) -> Vec<PartFeatures> {
    let parts: Vec<_> = tracks.iter().map(|(p, _)| *p).collect();
    let orientations: Vec<_> = tracks.iter().map(|(_, o)| *o).collect();
    part_features(fmap, &parts, &orientations, pooling)
}

/// Memory samples re-extracted per batch after a weight update.
pub const REFRESH_BATCH: usize = 16;

/// What the builder thread hands back for new weights: the session (the whole
/// graph, or the tail where the frame path is cut), the memory's features (by
/// sample id) as of when the weights came, computed with it, and the heads it
/// computed for samples that had none.
struct Rebuilt {
    session: OnnxFramePath,
    tail: bool,
    /// The pretrained tail, when the cut wanted one and had none yet.
    pretrained_tail: Option<OnnxFramePath>,
    features: Vec<(u64, PartFeatures)>,
    heads: Vec<(u64, Head)>,
}

/// A memory sample as of a weight update: (sample id, patch, parts, orientation, cached head).
type SnapshotSample = (u64, Vec<u8>, rpf_proto::BodyParts, rpf_proto::Orientation, Option<Head>);

/// The memory as of a weight update.
type MemorySnapshot = Vec<SnapshotSample>;

/// Off the frame path: the memory's part features with a new whole-graph session, in batches.
fn extract_snapshot(
    session: &mut OnnxFramePath,
    snapshot: &MemorySnapshot,
    (w, h): (usize, usize),
    pooling: PartPooling,
) -> Result<Vec<(u64, PartFeatures)>, FramePathError> {
    let mut out = Vec::with_capacity(snapshot.len());
    for chunk in snapshot.chunks(REFRESH_BATCH) {
        let refs: Vec<&[u8]> = chunk.iter().map(|(_, p, ..)| p.as_slice()).collect();
        let x = preprocess::batch(&refs, w, h, Device::Cpu);
        let fmap = session.featuremap(&x)?;
        out.extend(chunk.iter().map(|(id, ..)| *id).zip(part_features_of(&fmap, &snapshot_meta(chunk), pooling)));
    }
    Ok(out)
}

/// (parts, orientation) of memory-snapshot samples, as `part_features_of` takes them.
fn snapshot_meta(chunk: &[SnapshotSample]) -> Vec<(rpf_proto::BodyParts, rpf_proto::Orientation)> {
    chunk.iter().map(|(_, _, p, o, _)| (*p, *o)).collect()
}

/// Off the frame path, where the frame path is cut: heads for the samples that
/// have none (with the builder's head), then every sample's tail with the new
/// tail session, in batches. Returns the features and the new heads.
#[allow(clippy::type_complexity)]
fn extract_snapshot_tails(
    tail: &mut OnnxFramePath,
    head: &std::sync::Mutex<Option<OnnxFramePath>>,
    head_model: &(std::path::PathBuf, std::sync::Arc<Vec<u8>>, usize),
    dims: &[i64],
    snapshot: &MemorySnapshot,
    (w, h): (usize, usize),
    pooling: PartPooling,
) -> Result<(Vec<(u64, PartFeatures)>, Vec<(u64, Head)>), FramePathError> {
    let missing: Vec<&SnapshotSample> = snapshot.iter().filter(|s| s.4.is_none()).collect();
    let mut new_heads: std::collections::HashMap<u64, Head> = std::collections::HashMap::new();
    for chunk in missing.chunks(REFRESH_BATCH) {
        let refs: Vec<&[u8]> = chunk.iter().map(|(_, p, ..)| p.as_slice()).collect();
        let x = preprocess::batch(&refs, w, h, Device::Cpu);
        let mut head = head.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if head.is_none() {
            let (path, bytes, threads) = head_model;
            *head = Some(OnnxFramePath::part_from_bytes(path, bytes, *threads, "images")?);
        }
        let heads = CutPath::heads_of(head.as_mut().expect("made above"), &x)?;
        new_heads.extend(chunk.iter().map(|(id, ..)| *id).zip(heads));
    }
    let mut out = Vec::with_capacity(snapshot.len());
    for chunk in snapshot.chunks(REFRESH_BATCH) {
        let heads: Vec<&Head> = chunk.iter().map(|(id, _, _, _, head)| head.as_ref().unwrap_or_else(|| &new_heads[id])).collect();
        let fmap = tail.featuremap(&heads_batch(dims, &heads))?;
        out.extend(chunk.iter().map(|(id, ..)| *id).zip(part_features_of(&fmap, &snapshot_meta(chunk), pooling)));
    }
    Ok((out, new_heads.into_iter().collect()))
}

impl TargetReid {
    pub fn new(config: &ReidConfig, initial: InitialTarget, device: Device) -> Result<TargetReid, ReidError> {
        config.check_ridge_lambdas().map_err(ReidError::Config)?;
        let verifier = match config.weights_verify_key.as_str() {
            "" => None,
            path => {
                let v = WeightsVerifier::from_pem_file(Path::new(path)).map_err(|e| ReidError::Config(format!("weights_verify_key: {e}")))?;
                tracing::info!(key = %format_args!("{:016x}", v.key_id()), "only weights signed by this key are applied");
                Some(v)
            }
        };
        let mut extractor = Extractor::new(config.backbone, device);
        extractor.load(Path::new(&config.weights))?;
        if device == Device::Cpu {
            extractor.use_channels_last();
        }
        let anchored = config.pretrained_anchor && config.rule == crate::lifecycle::Rule::Rpf;
        let patch = (config.patch_width as usize, config.patch_height as usize);
        // `pretrained_bytes`: the export patched with the pretrained weights, which the anchor's session reuses.
        let (onnx, onnx_graph, cut, pretrained_bytes) = match config.engine {
            crate::Engine::Libtorch => (None, None, None, None),
            crate::Engine::OnnxRuntime => {
                let path = Path::new(&config.onnx_featuremap);
                let graph = read_graph(path)?;
                let bytes = patched_model(path, &graph, &extractor)?;
                let cut = match extractor.stage_index(CUT_STAGE) {
                    None => None,
                    Some(_) => match CutPath::new(path, &bytes, config.threads, patch, anchored) {
                        Ok(c) => Some(c),
                        Err(e) => {
                            tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "the frame path could not be cut before {CUT_STAGE}; it runs the whole graph");
                            None
                        }
                    },
                };
                // The whole graph only where it is not cut (a cut that ends later falls back to libtorch until the whole graph's next build).
                let session = match cut {
                    Some(_) => None,
                    None => Some(OnnxFramePath::from_bytes(path, &bytes, config.threads)?),
                };
                (session, Some(std::sync::Arc::new(graph)), cut, Some(bytes))
            }
        };
        // The anchor is part of rpf's rule: `paper` stays Algorithm 1 as published.
        let anchor = match (&pretrained_bytes, anchored) {
            (_, false) => None,
            (Some(bytes), true) => {
                let session = OnnxFramePath::from_bytes(Path::new(&config.onnx_featuremap), bytes, config.threads)?;
                Some(AnchorPath { anchor: Anchor::default(), pretrained: PretrainedPath::Onnx(session) })
            }
            (None, true) => {
                let mut pretrained = Extractor::new(config.backbone, device);
                pretrained.load(Path::new(&config.weights))?;
                if device == Device::Cpu {
                    pretrained.use_channels_last();
                }
                Some(AnchorPath { anchor: Anchor::default(), pretrained: PretrainedPath::Libtorch(pretrained) })
            }
        };
        let witness = match config.witness && config.rule == crate::lifecycle::Rule::Rpf {
            false => None,
            true => Some(
                Witness::open(Path::new(&config.witness_model), config.threads, (config.patch_width as usize, config.patch_height as usize))
                    .map_err(|e| ReidError::Config(format!("witness_model: {}", rpf_runtime::ErrorChain(&e))))?,
            ),
        };
        Ok(TargetReid {
            anchor,
            witness,
            onnx,
            onnx_graph,
            pending: None,
            config: config.clone(),
            extractor,
            weights_version: 0,
            memory: match config.rule {
                crate::lifecycle::Rule::Paper => ShortTermMemory::new(config.short_term_size),
                crate::lifecycle::Rule::Rpf => ShortTermMemory::keeping_views(config.short_term_size),
            },
            classifiers: PartClassifiers::default(),
            lifecycle: Lifecycle::new(LifecycleParams::from(config)),
            initial,
            next_sample_id: 0,
            last_confidence: 0.0,
            coasting: Coasting::new(
                if config.rule == crate::lifecycle::Rule::Rpf { config.coast_frames } else { 0 },
                // No share exceeds it: hidden boxes coast too.
                if config.coast_hidden { f32::INFINITY } else { config.overlap_guard },
            ),
            applied: None,
            verifier,
            cut,
            frame_heads: Vec::new(),
            lock_on_reference: None,
        })
    }

    /// The state a restarted reid continues from (see [`crate::snapshot`]).
    pub fn snapshot(&self, robot: &str, frame_seq: u64) -> ReidSnapshot {
        ReidSnapshot {
            saved_unix_ms: crate::snapshot::unix_ms(),
            robot: robot.to_string(),
            weights: self.applied.as_deref().cloned(),
            memory: self.memory.iter().cloned().collect(),
            lifecycle: self.lifecycle.snapshot(),
            anchor_contradicted: self.anchor.as_ref().map(|a| a.anchor.contradicted()).unwrap_or_default(),
            next_sample_id: self.next_sample_id,
            frame_seq,
        }
    }

    /// Continues from a snapshot: its weights in use (waiting for their session),
    /// its memory, the classifiers refit on it, its lifecycle. On an error
    /// nothing of the snapshot is used.
    pub fn restore(&mut self, s: &ReidSnapshot) -> Result<(), ReidError> {
        if let Some(w) = &s.weights {
            self.apply_weights(w)?;
            self.wait_for_weights();
            if self.weights_version != w.version {
                return Err(ReidError::Weights { version: w.version, why: WeightsRejected::SnapshotDidNotBuild });
            }
        }
        self.memory.clear();
        for m in &s.memory {
            self.memory.push(m.clone());
        }
        // Features from other weights than those now in use are recomputed; the anchor's from the patches.
        self.fill_anchor_features();
        self.refresh_memory();
        self.lifecycle = Lifecycle::restore(LifecycleParams::from(&self.config), &s.lifecycle);
        self.coasting.clear();
        if let Some(a) = self.anchor.as_mut() {
            a.anchor.restore_contradicted(&s.anchor_contradicted);
        }
        self.next_sample_id = s.next_sample_id;
        Ok(())
    }

    /// The target's track id, if one is chosen.
    pub fn target(&self) -> Option<u64> {
        self.lifecycle.target()
    }

    /// Replaces the rule that picks the initial target (while none is chosen yet).
    pub fn set_initial_target(&mut self, initial: InitialTarget) {
        self.initial = initial;
    }

    pub fn weights_version(&self) -> u64 {
        self.weights_version
    }

    /// Memory samples whose frozen-stage output is cached (`None`: the frame path is not cut).
    pub fn cached_heads(&self) -> Option<usize> {
        self.cut.as_ref().map(|c| c.heads.len())
    }

    pub fn state(&self) -> LifecycleState {
        self.lifecycle.state()
    }

    fn patch_size(&self) -> (usize, usize) {
        (self.config.patch_width as usize, self.config.patch_height as usize)
    }

    /// Part features of patches with the weights in use (the frame path's), in one batch.
    pub fn frame_path_features(&mut self, patches: &[&[u8]], tracks: &[(rpf_proto::BodyParts, rpf_proto::Orientation)]) -> Vec<PartFeatures> {
        self.features_and_heads(patches, tracks).0
    }

    /// The frame path's part features, and the heads where the frame path is cut (else empty).
    fn features_and_heads(&mut self, patches: &[&[u8]], tracks: &[(rpf_proto::BodyParts, rpf_proto::Orientation)]) -> (Vec<PartFeatures>, Vec<Head>) {
        if patches.is_empty() {
            return (vec![], vec![]);
        }
        let (w, h) = self.patch_size();
        let device = self.extractor.vs.device();
        let x = preprocess::batch(patches, w, h, device);
        if let Some(cut) = self.cut.as_mut() {
            let cut_run = CutPath::heads_of(&mut cut.head, &x).and_then(|heads| {
                let refs: Vec<&Head> = heads.iter().collect();
                let fmap = cut.tail.featuremap(&heads_batch(&cut.dims, &refs))?;
                Ok((fmap, heads))
            });
            match cut_run {
                Ok((fmap, heads)) => return (part_features_of(&fmap, tracks, self.config.part_pooling), heads),
                Err(e) => {
                    tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "the cut frame path failed; this batch on libtorch");
                    return (part_features_of(&libtorch_featuremap(&self.extractor, &x), tracks, self.config.part_pooling), vec![]);
                }
            }
        }
        (self.whole_graph_features(&x, tracks), vec![])
    }

    /// Part features of a preprocessed batch on the whole graph (ONNX Runtime, else libtorch).
    fn whole_graph_features(&mut self, x: &tch::Tensor, tracks: &[(rpf_proto::BodyParts, rpf_proto::Orientation)]) -> Vec<PartFeatures> {
        let x = x.shallow_clone();
        let from_onnx = self.onnx.as_mut().map(|o| o.featuremap(&x));
        let fmap = match from_onnx {
            Some(Ok(f)) => f,
            other => {
                if let Some(Err(e)) = other {
                    tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "ONNX Runtime frame path failed; this batch on libtorch");
                }
                libtorch_featuremap(&self.extractor, &x)
            }
        };
        part_features_of(&fmap, tracks, self.config.part_pooling)
    }

    /// Whether the frame path still runs the pretrained weights (no trainer weights in use or coming).
    fn frame_path_is_pretrained(&self) -> bool {
        self.weights_version == 0 && self.pending.is_none()
    }

    /// The pretrained extractor's part features of patches (the anchor's), in one batch:
    /// the frame path's own while no trainer weights are in use.
    pub fn anchor_features(&mut self, patches: &[&[u8]], tracks: &[(rpf_proto::BodyParts, rpf_proto::Orientation)]) -> Vec<PartFeatures> {
        if self.frame_path_is_pretrained() || patches.is_empty() {
            return self.frame_path_features(patches, tracks);
        }
        let (w, h) = self.patch_size();
        let Some(a) = self.anchor.as_mut() else { return vec![] };
        let fmap = match &mut a.pretrained {
            PretrainedPath::Onnx(session) => match session.featuremap(&preprocess::batch(patches, w, h, Device::Cpu)) {
                Ok(f) => f,
                Err(e) => {
                    tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "the anchor's frame path failed; no anchor for this batch");
                    return vec![];
                }
            },
            PretrainedPath::Libtorch(extractor) => libtorch_featuremap(extractor, &preprocess::batch(patches, w, h, extractor.vs.device())),
        };
        part_features_of(&fmap, tracks, self.config.part_pooling)
    }

    /// Anchor features for memory samples that have none (a restored snapshot).
    fn fill_anchor_features(&mut self) {
        if self.anchor.is_none() {
            return;
        }
        let missing: Vec<(u64, Vec<u8>, rpf_proto::BodyParts, rpf_proto::Orientation)> =
            self.memory.iter().filter(|s| s.anchor.is_none() && !s.patch.is_empty()).map(|s| (s.id, s.patch.clone(), s.parts, s.orientation)).collect();
        let mut by_id = std::collections::HashMap::new();
        for chunk in missing.chunks(REFRESH_BATCH) {
            let refs: Vec<&[u8]> = chunk.iter().map(|(_, p, _, _)| p.as_slice()).collect();
            let meta: Vec<_> = chunk.iter().map(|(_, _, p, o)| (*p, *o)).collect();
            // Restored weights are in use here, so this is the anchor's own path.
            let feats = self.anchor_features(&refs, &meta);
            by_id.extend(chunk.iter().map(|(id, ..)| *id).zip(feats));
        }
        for s in self.memory.iter_mut().filter(|s| s.anchor.is_none()) {
            s.anchor = by_id.remove(&s.id);
        }
    }

    /// Puts a finished session build in use, with the memory features it computed
    /// (or logs why it failed; the previous one stays). Samples that entered the
    /// memory after the snapshot are re-extracted here; then the classifiers refit.
    fn install(&mut self, weights: std::sync::Arc<ModelWeights>, built: Result<Rebuilt, FramePathError>) {
        let version = weights.version;
        match built {
            Ok(Rebuilt { session, tail, pretrained_tail, features, heads }) => {
                match (tail, self.cut.as_mut()) {
                    (true, Some(cut)) => {
                        cut.tail = session;
                        cut.heads.extend(heads);
                        if cut.pretrained_tail.is_none() {
                            cut.pretrained_tail = pretrained_tail;
                        }
                    }
                    // A tail built for a cut that has ended since: the whole graph's build comes next.
                    (true, None) => return,
                    (false, _) => self.onnx = Some(session),
                }
                self.weights_version = version;
                self.applied = Some(weights);
                let by_id: std::collections::HashMap<u64, PartFeatures> = features.into_iter().collect();
                for s in self.memory.stale_mut(version) {
                    if let Some(f) = by_id.get(&s.id) {
                        s.features = f.clone();
                        s.version = version;
                    }
                }
                self.refresh_memory();
            }
            Err(e) => tracing::warn!(version, error = %rpf_runtime::ErrorChain(&e), "could not build the frame path for these weights; the previous ones stay"),
        }
    }

    /// Swaps in an ONNX Runtime session built for newer weights, once it is ready.
    fn take_ready_session(&mut self) {
        let Some((_, rx)) = &self.pending else { return };
        match rx.try_recv() {
            Ok(built) => {
                let (weights, _) = self.pending.take().expect("checked");
                self.install(weights, built);
            }
            Err(std::sync::mpsc::TryRecvError::Empty) => {}
            Err(std::sync::mpsc::TryRecvError::Disconnected) => self.pending = None,
        }
    }

    /// The version of weights waiting to take effect (a session being built), if any.
    pub fn pending_version(&self) -> Option<u64> {
        self.pending.as_ref().map(|(w, _)| w.version)
    }

    /// Waits until weights given to [`TargetReid::apply_weights`] are in use (tests, lock-step evaluation).
    pub fn wait_for_weights(&mut self) {
        if let Some((weights, rx)) = self.pending.take() {
            if let Ok(built) = rx.recv() {
                self.install(weights, built);
            }
        }
    }

    /// One frame: the frame's pixels and its tracks.
    pub fn process(&mut self, frame_seq: u64, image: RgbView<'_>, tracks: &[Track]) -> FrameResult {
        self.take_ready_session();
        let (patches, feats) = self.frame_features(image, tracks);
        self.decide(frame_seq, (image.width, image.height), tracks, patches, feats, None)
    }

    /// Patches and part features of every track, with the weights in use.
    pub fn frame_features(&mut self, image: RgbView<'_>, tracks: &[Track]) -> (Vec<Vec<u8>>, Vec<PartFeatures>) {
        let (w, h) = self.patch_size();
        let patches: Vec<Vec<u8>> = tracks.iter().map(|t| crop_resize(image, &t.bbox, w, h)).collect();
        let refs: Vec<&[u8]> = patches.iter().map(|p| p.as_slice()).collect();
        let meta: Vec<_> = tracks.iter().map(|t| (t.detection.parts, t.orientation)).collect();
        let (feats, heads) = self.features_and_heads(&refs, &meta);
        // Kept for `decide`: a sample learned from this frame keeps its head.
        self.frame_heads = heads;
        (patches, feats)
    }

    /// One frame from features computed before (lock-step replay of the fixed
    /// extractor: features depend only on the frame, the track and the weights).
    /// `patches` may be empty when nothing will train on them. `anchor`: the
    /// pretrained extractor's features of the same tracks when they were computed
    /// before (lock-step: the sequence cache); without them the anchor computes
    /// them from `patches` where it needs them.
    pub fn process_features(
        &mut self,
        frame_seq: u64,
        image_size: (u32, u32),
        tracks: &[Track],
        patches: Vec<Vec<u8>>,
        feats: Vec<PartFeatures>,
        anchor: Option<Vec<PartFeatures>>,
    ) -> FrameResult {
        self.take_ready_session();
        self.decide(frame_seq, image_size, tracks, patches, feats, anchor)
    }

    fn decide(
        &mut self,
        frame_seq: u64,
        (width, height): (u32, u32),
        tracks: &[Track],
        patches: Vec<Vec<u8>>,
        feats: Vec<PartFeatures>,
        anchor_feats: Option<Vec<PartFeatures>>,
    ) -> FrameResult {
        let (w, h) = self.patch_size();
        // The heads of these tracks, when `frame_features` computed them for this frame.
        let heads = Some(std::mem::take(&mut self.frame_heads)).filter(|h| h.len() == tracks.len() && !h.is_empty());
        let across_views = self.config.rule == crate::lifecycle::Rule::Rpf;
        let part_scores: Vec<[Option<f32>; crate::part_features::PARTS]> =
            feats.iter().map(|f| if across_views { self.classifiers.part_scores_across_views(f) } else { self.classifiers.part_scores(f) }).collect();
        let mut chosen = None;
        if self.lifecycle.state() == LifecycleState::Initial {
            if let Some(id) = self.initial.choose(frame_seq, tracks, (width, height)) {
                self.lifecycle.choose_target(id);
                chosen = Some(id);
            }
        }
        // The anchor's features: given (lock-step's cache), or extracted where they decide something.
        let mut anchor_feats = anchor_feats.filter(|a| a.len() == tracks.len());
        let judging_lock_on = self.lifecycle.judging_lock_on();
        if anchor_feats.is_none() && judging_lock_on {
            anchor_feats = self.anchor_features_of_frame(tracks, &patches, &feats, heads.as_deref());
        }
        let lock_on = self.lock_on_similarities(judging_lock_on, chosen, tracks, anchor_feats.as_deref().unwrap_or(&feats));
        let reidentifying = self.lifecycle.state() == LifecycleState::Reidentifying;
        if anchor_feats.is_none() && self.config.anchor_reid && reidentifying && self.anchor.is_some() {
            anchor_feats = self.anchor_features_of_frame(tracks, &patches, &feats, heads.as_deref());
        }
        let anchor_scores_of = |anchor: &Option<AnchorPath>, feats: &Option<Vec<PartFeatures>>| match (anchor, feats) {
            (Some(a), Some(f)) if a.anchor.fitted() => Some(a.anchor.scores(f)),
            _ => None,
        };
        let mut anchor_scores = anchor_scores_of(&self.anchor, &anchor_feats);
        let scores: Vec<f32> = part_scores.iter().map(PartClassifiers::mean).collect();
        let testimony = self.testimony(reidentifying, &scores, &patches);
        // Only `unfamiliar_view` reads it: off, no per-frame count of the memory.
        let composition = self.config.unfamiliar_view.then(|| self.memory.composition());
        let obs: Vec<Observation> = tracks
            .iter()
            .zip(&scores)
            .enumerate()
            .map(|(i, (t, &score))| Observation {
                id: t.id,
                score,
                bbox: t.bbox,
                anchor: anchor_scores.as_ref().map(|a| a[i]),
                witness: testimony.get(i).copied().flatten(),
                view_samples: composition.as_ref().zip(feats.get(i)).and_then(|(c, f)| view_samples(f, c)),
                lock_on: lock_on.get(i).copied().flatten(),
            })
            .collect();
        // Occluders are learned as "other" to teach the online learning the
        // look-alike; the pretrained extractor's classifiers lost by them (README).
        self.lifecycle.set_occluder_negatives(self.config.occluder_negatives && !self.frame_path_is_pretrained());
        // A handover needs scores that tell people apart: with the pretrained
        // extractor everyone scores 0.4-0.7, and it cost PETS09 and the demo (README).
        self.lifecycle.set_handover(self.config.handover && !self.frame_path_is_pretrained());
        let mut decision = self.lifecycle.step_observed(&obs);
        let learns_something = decision.learn || !decision.occluder_negatives.is_empty();
        if learns_something && anchor_feats.is_none() && self.anchor.is_some() {
            anchor_feats = self.anchor_features_of_frame(tracks, &patches, &feats, heads.as_deref());
            // For the published scores only: the decision is taken.
            anchor_scores = anchor_scores_of(&self.anchor, &anchor_feats);
        }
        if let (true, LifecycleState::Tracking, Some(id), Some(a)) = (reidentifying, decision.state, decision.target_id, self.anchor.as_mut()) {
            a.anchor.confirmed(id);
        }
        // The scores above are the verdict's input (an unfitted anchor has none: it cannot disagree).
        if let (Some(scores), Some(target)) = (&anchor_scores, decision.target_id) {
            // Initial training learns from the chosen box, which vouches for itself.
            if learns_something && decision.state == LifecycleState::Tracking {
                if let Some(i) = tracks.iter().position(|t| t.id == target) {
                    let ids: Vec<u64> = tracks.iter().map(|t| t.id).collect();
                    let verdict = match self.anchor.as_mut() {
                        Some(a) if self.config.anchor_contradiction => a.anchor.judge(&ids, scores, i, self.config.delta_sw),
                        _ => Anchor::verdict_on_scores(&ids, scores, i, self.config.delta_sw),
                    };
                    if let Verdict::Disagrees(why) = verdict {
                        decision.learn = false;
                        decision.occluder_negatives.clear();
                        decision.reason = format!("{}; {why}: not learned", decision.reason);
                    }
                }
            }
        }
        let mut samples = None;
        if decision.learn || !decision.occluder_negatives.is_empty() {
            // On an occluded frame only the occluders in front of the target are learned.
            let target = decision.target_id.filter(|_| decision.learn);
            let mut out = Vec::new();
            let mut patches = patches.into_iter();
            for (k, (t, f)) in tracks.iter().zip(feats.iter()).enumerate() {
                let patch = patches.next().unwrap_or_default();
                let label = if Some(t.id) == target {
                    SampleLabel::Target
                } else if (decision.learn && decision.negatives.contains(&t.id)) || decision.occluder_negatives.contains(&t.id) {
                    SampleLabel::Other
                } else {
                    continue;
                };
                if let (Some(cut), Some(heads)) = (self.cut.as_mut(), &heads) {
                    cut.heads.insert(self.next_sample_id, heads[k].clone());
                }
                self.memory.push(MemorySample {
                    id: self.next_sample_id,
                    patch: patch.clone(),
                    parts: t.detection.parts,
                    orientation: t.orientation,
                    label,
                    features: f.clone(),
                    anchor: anchor_feats.as_ref().map(|a| a[k].clone()),
                    version: self.weights_version,
                });
                out.push(TrainingSample {
                    sample_id: self.next_sample_id,
                    frame_seq,
                    track_id: t.id,
                    label,
                    orientation: t.orientation,
                    parts: t.detection.parts,
                    patch: Patch { width: w as u32, height: h as u32, rgb: patch },
                });
                self.next_sample_id += 1;
            }
            self.refit();
            samples = Some(TrainingSamples { frame_seq, samples: out, ..Default::default() });
        }
        let target = decision.target_id.and_then(|id| tracks.iter().find(|t| t.id == id));
        let boxes: Vec<(u64, rpf_proto::BBox)> = tracks.iter().map(|t| (t.id, t.bbox)).collect();
        let coasted = self.coasting.step(target.map(|t| (t.id, t.bbox)), &boxes, (width, height));
        if let Some((id, _)) = coasted {
            decision.reason = format!("{}; coasted: target id {id} not in the tracker's output, its last box moved at its last velocity", decision.reason);
        }
        let state = TargetState {
            frame_seq,
            state: decision.state,
            target_id: target.map(|t| t.id).or(coasted.map(|c| c.0)),
            bbox: target.map(|t| t.bbox).or(coasted.map(|c| c.1)),
            // A coasted box has no score of its own: the last decided one, as a carried frame.
            confidence: match coasted {
                Some(_) => self.last_confidence,
                None => target.and_then(|t| obs.iter().find(|o| o.id == t.id)).map_or(0.0, |o| o.score),
            },
            image_width: width,
            image_height: height,
            scores: obs
                .iter()
                .zip(&part_scores)
                .zip(&feats)
                .enumerate()
                .map(|(i, ((o, p), f))| TrackScore {
                    track_id: o.id,
                    score: o.score,
                    parts: *p,
                    evidence: decision.evidence.iter().find(|(id, _)| *id == o.id).map_or(o.score, |(_, e)| *e),
                    target_similarity: self.memory.nearest_similarity(f, SampleLabel::Target),
                    other_similarity: self.memory.nearest_similarity(f, SampleLabel::Other),
                    anchor: anchor_scores.as_ref().map(|a| a[i]),
                })
                .collect(),
            weights_version: self.weights_version,
            decision: decision.reason,
            learned: decision.learn,
            memory: self.memory.composition(),
            carried: false,
            coasted: coasted.is_some(),
        };
        self.last_confidence = state.confidence;
        FrameResult { state, samples }
    }

    /// While re-identifying, the witness's testimony on every track above δ_sw
    /// (a candidate cannot pass without recent scores above δ_reid); `None`
    /// elsewhere, and where the witness is off, has no patch or fails (logged).
    fn testimony(&mut self, reidentifying: bool, scores: &[f32], patches: &[Vec<u8>]) -> Vec<Option<Testimony>> {
        let mut out = vec![None; scores.len()];
        let Some(witness) = self.witness.as_mut().filter(|_| reidentifying && patches.len() == scores.len()) else {
            return out;
        };
        let asked: Vec<usize> = (0..scores.len()).filter(|&i| scores[i] > self.config.delta_sw).collect();
        if asked.is_empty() {
            return out;
        }
        let candidates: Vec<&[u8]> = asked.iter().map(|&i| patches[i].as_slice()).collect();
        match witness.testify(&candidates, &self.memory) {
            Ok(said) => {
                for (i, t) in asked.into_iter().zip(said) {
                    out[i] = t;
                }
            }
            Err(e) => tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "the witness could not testify"),
        }
        out
    }

    /// While the lifecycle judges a split of the chosen box ([`crate::lock_on_split`]):
    /// each track's whole-body similarity to the chosen box, from `feats` (the
    /// pretrained ones where there are any). On the frame the target is `chosen`,
    /// its feature becomes the chosen box's. Empty when not judging.
    fn lock_on_similarities(&mut self, judging: bool, chosen: Option<u64>, tracks: &[Track], feats: &[PartFeatures]) -> Vec<Option<f32>> {
        if !judging || feats.len() != tracks.len() {
            return vec![];
        }
        if let Some(i) = chosen.and_then(|id| tracks.iter().position(|t| t.id == id)) {
            self.lock_on_reference = feats[i].whole_body().map(<[f32]>::to_vec);
        }
        let Some(reference) = self.lock_on_reference.as_deref() else { return vec![] };
        feats.iter().map(|f| f.whole_body().map(|w| crate::part_features::similarity(w, reference))).collect()
    }

    /// The anchor's features for this frame's tracks, extracted only where
    /// the frame path's are not already the pretrained ones.
    fn anchor_features_of_frame(&mut self, tracks: &[Track], patches: &[Vec<u8>], feats: &[PartFeatures], heads: Option<&[Head]>) -> Option<Vec<PartFeatures>> {
        if self.frame_path_is_pretrained() {
            return Some(feats.to_vec());
        }
        // Where the frame path is cut, the pretrained tail on this frame's heads.
        if let (Some(cut), Some(heads), true) = (self.cut.as_mut(), heads, self.anchor.is_some()) {
            if let Some(pretrained) = cut.pretrained_tail.as_mut() {
                let refs: Vec<&Head> = heads.iter().collect();
                match pretrained.featuremap(&heads_batch(&cut.dims, &refs)) {
                    Ok(fmap) => {
                        let meta: Vec<_> = tracks.iter().map(|t| (t.detection.parts, t.orientation)).collect();
                        return Some(part_features_of(&fmap, &meta, self.config.part_pooling));
                    }
                    Err(e) => tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "the anchor's tail failed; the whole pretrained graph instead"),
                }
            }
        }
        if patches.len() != tracks.len() {
            return None;
        }
        let refs: Vec<&[u8]> = patches.iter().map(|p| p.as_slice()).collect();
        let meta: Vec<_> = tracks.iter().map(|t| (t.detection.parts, t.orientation)).collect();
        Some(self.anchor_features(&refs, &meta)).filter(|a| a.len() == tracks.len())
    }

    /// The state for tracks reid has no pixels for (their frame was dropped
    /// on the way, or reid is behind and answers the newest tracks first): the
    /// tracker keeps the target's id between frames, so the target is that
    /// id's box in these tracks, at the last decided confidence. Nothing is
    /// scored or learned and the lifecycle does not step: the next decided
    /// frame judges the id again (and drops it if it switched).
    pub fn carry(&self, frame_seq: u64, (width, height): (u32, u32), tracks: &[Track]) -> TargetState {
        let target = self.lifecycle.target().and_then(|id| tracks.iter().find(|t| t.id == id));
        let decision = match (self.lifecycle.target(), target) {
            (Some(id), Some(_)) => format!("carried: no pixels for this frame; target id {id} from the tracker"),
            (Some(id), None) => format!("carried: no pixels for this frame; target id {id} not in its tracks"),
            (None, _) => "carried: no pixels for this frame; no target".to_string(),
        };
        TargetState {
            frame_seq,
            state: self.lifecycle.state(),
            target_id: target.map(|t| t.id),
            bbox: target.map(|t| t.bbox),
            confidence: target.map_or(0.0, |_| self.last_confidence),
            image_width: width,
            image_height: height,
            scores: vec![],
            weights_version: self.weights_version,
            decision,
            learned: false,
            memory: self.memory.composition(),
            carried: true,
            coasted: false,
        }
    }

    fn refit(&mut self) {
        if let Some(cut) = self.cut.as_mut() {
            let ids: std::collections::HashSet<u64> = self.memory.iter().map(|s| s.id).collect();
            cut.heads.retain(|id, _| ids.contains(id));
        }
        let choose = self.config.rule == crate::lifecycle::Rule::Rpf && !self.config.ridge_lambda_candidates.is_empty();
        self.classifiers = if choose {
            PartClassifiers::fit_choosing_lambda(&self.memory, &self.config.ridge_lambda_candidates, self.config.min_positive_samples)
        } else {
            PartClassifiers::fit(&self.memory, self.config.ridge_lambda, self.config.min_positive_samples)
        };
        if let Some(a) = self.anchor.as_mut() {
            a.anchor.refit(&self.memory, self.config.ridge_lambda, self.config.min_positive_samples);
        }
    }

    /// Applies trainer weights: checks version, checksum, architecture, names and
    /// shapes and copies them in; once they are in use the memory's features are
    /// recomputed with them and the classifiers refit, in the same step (the
    /// classifier must never score new features with a fit on old ones). On
    /// any error nothing changes.
    pub fn apply_weights(&mut self, w: &ModelWeights) -> Result<(), ReidError> {
        let reject = |why: WeightsRejected| ReidError::Weights { version: w.version, why };
        let newest = self.weights_version.max(self.pending_version().unwrap_or(0));
        if w.version <= newest {
            return Err(reject(WeightsRejected::NotNewer { newest }));
        }
        if let Some(v) = &self.verifier {
            v.verify(w).map_err(|e| reject(e.into()))?;
        }
        crate::model::weights::apply(&mut self.extractor, w).map_err(|e| reject(e.into()))?;
        if let Some(cut_at) = self.extractor.stage_index(CUT_STAGE).filter(|_| self.cut.is_some()) {
            let stage_of = |name: &str| self.extractor.stage_index(name.split('.').next().unwrap_or_default());
            if let Some(t) = w.tensors.iter().find(|t| stage_of(&t.name).is_some_and(|i| i < cut_at)) {
                tracing::warn!(version = w.version, tensor = %t.name, "these weights change a stage before {CUT_STAGE}: the frame path is no longer cut");
                self.cut = None;
            }
        }
        if let (Some(graph), Some(cut)) = (&self.onnx_graph, &self.cut) {
            // Only the tail is rebuilt; the memory's tails run on their cached heads.
            let path = std::path::PathBuf::from(&self.config.onnx_featuremap);
            let bytes = patched_model(&path, graph, &self.extractor).map_err(|e| reject(e.into()))?;
            let split = split_model(&path, &bytes, CUT_STAGE, Some(&cut.dims)).map_err(|e| reject(e.into()))?;
            let (threads, size, dims, boundary) = (self.config.threads, self.patch_size(), cut.dims.clone(), cut.boundary.clone());
            let pooling = self.config.part_pooling;
            let head = cut.builder_head.clone();
            let head_model = (path.clone(), cut.head_model.clone(), threads);
            // The pretrained tail's session, if the anchor wants one and it is not made yet.
            let pretrained_tail_model = cut.pretrained_tail_model.clone().filter(|_| cut.pretrained_tail.is_none());
            let snapshot: MemorySnapshot = self.memory.iter().map(|s| (s.id, s.patch.clone(), s.parts, s.orientation, cut.heads.get(&s.id).cloned())).collect();
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::Builder::new()
                .name("rpf-reid-onnx-build".into())
                .spawn(move || {
                    let built = OnnxFramePath::part_from_bytes(&path, &split.tail, threads, &boundary).and_then(|mut session| {
                        let (features, heads) = extract_snapshot_tails(&mut session, &head, &head_model, &dims, &snapshot, size, pooling)?;
                        let pretrained_tail = pretrained_tail_model.map(|m| OnnxFramePath::part_from_bytes(&path, &m, threads, &boundary)).transpose()?;
                        Ok(Rebuilt { session, tail: true, pretrained_tail, features, heads })
                    });
                    let _ = tx.send(built);
                })
                .map_err(|e| reject(WeightsRejected::BuildThread(e)))?;
            self.pending = Some((std::sync::Arc::new(w.clone()), rx));
            return Ok(());
        }
        if let Some(graph) = &self.onnx_graph {
            // A new session with these weights is built off the frame path and
            // swapped in between frames; until then the previous one runs.
            let path = std::path::PathBuf::from(&self.config.onnx_featuremap);
            let bytes = patched_model(&path, graph, &self.extractor).map_err(|e| reject(e.into()))?;
            let threads = self.config.threads;
            let size = self.patch_size();
            let pooling = self.config.part_pooling;
            let snapshot: MemorySnapshot = self.memory.iter().map(|s| (s.id, s.patch.clone(), s.parts, s.orientation, None)).collect();
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::Builder::new()
                .name("rpf-reid-onnx-build".into())
                .spawn(move || {
                    let built = OnnxFramePath::from_bytes(&path, &bytes, threads).and_then(|mut session| {
                        let features = extract_snapshot(&mut session, &snapshot, size, pooling)?;
                        Ok(Rebuilt { session, tail: false, pretrained_tail: None, features, heads: vec![] })
                    });
                    let _ = tx.send(built);
                })
                .map_err(|e| reject(WeightsRejected::BuildThread(e)))?;
            self.pending = Some((std::sync::Arc::new(w.clone()), rx));
            return Ok(());
        }
        self.weights_version = w.version;
        self.applied = Some(std::sync::Arc::new(w.clone()));
        self.refresh_memory();
        Ok(())
    }

    /// Recomputes the features of every memory sample older than the weights in
    /// use, then refits: the classifier never scores new features with a fit on
    /// old ones. With ONNX Runtime the builder thread has done the memory as of
    /// the update already, so only samples added since are left here; on
    /// libtorch it is the whole memory (|S| = 64 patches).
    fn refresh_memory(&mut self) {
        let version = self.weights_version;
        loop {
            let stale: Vec<(u64, Vec<u8>, rpf_proto::BodyParts, rpf_proto::Orientation)> =
                self.memory.stale_mut(version).take(REFRESH_BATCH).map(|s| (s.id, s.patch.clone(), s.parts, s.orientation)).collect();
            if stale.is_empty() {
                break;
            }
            let meta: Vec<_> = stale.iter().map(|(_, _, p, o)| (*p, *o)).collect();
            // Where the frame path is cut and every head is cached, the tail alone.
            let from_heads = self.cut.as_mut().and_then(|cut| {
                let heads: Option<Vec<&Head>> = stale.iter().map(|(id, ..)| cut.heads.get(id)).collect();
                heads.and_then(|h| cut.tail.featuremap(&heads_batch(&cut.dims, &h)).ok())
            });
            let feats = match from_heads {
                Some(fmap) => part_features_of(&fmap, &meta, self.config.part_pooling),
                None => {
                    let refs: Vec<&[u8]> = stale.iter().map(|(_, p, ..)| p.as_slice()).collect();
                    self.frame_path_features(&refs, &meta)
                }
            };
            for (s, f) in self.memory.stale_mut(version).zip(feats) {
                s.features = f;
                s.version = version;
            }
        }
        self.refit();
    }

    /// The trainable tensors from `stage` on, as the trainer would publish them.
    pub fn export_weights(&self, from_stage: &str, version: u64) -> ModelWeights {
        crate::model::weights::export(&self.extractor, from_stage, version)
    }
}

/// The memory's target samples of the view `f` is seen in: front parts only,
/// back parts only, or `None` for an unknown orientation (both halves filled)
/// and for a person with no visible part.
fn view_samples(f: &PartFeatures, memory: &rpf_proto::MemoryComposition) -> Option<usize> {
    let half = crate::part_features::PARTS / 2;
    let (front, back) = (f.visible[..half].iter().any(|v| *v), f.visible[half..].iter().any(|v| *v));
    match (front, back) {
        (true, false) => Some(memory.target_front as usize),
        (false, true) => Some(memory.target_back as usize),
        _ => None,
    }
}
