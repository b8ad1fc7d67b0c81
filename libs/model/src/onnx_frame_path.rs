//! The frame path on ONNX Runtime with the trainer's weights.
//!
//! ONNX Runtime runs OSNet several times faster than libtorch on a small CPU,
//! but the reference export (`osnet_x0_25_market1501_featuremap.onnx`) has
//! every BatchNorm folded into the convolution before it, under generated
//! names (`onnx::Conv_1034`). So the network keeps its one definition here in
//! [`super::osnet`], and the ONNX file only lends its graph: its Conv nodes, in
//! graph order, are matched to the libtorch layers in the same forward order
//! (a conv that kept its name, e.g. `m.conv2.0.conv2a.conv1.weight`, maps by
//! name; a folded one takes the next conv + BatchNorm of [`OsNet::folded_layers`]),
//! shapes checked. A session is then created from the model's bytes with every
//! conv initializer overwritten by the values folded from the libtorch
//! variables — the trainer's weights — so both engines compute the same function.
//! (ONNX Runtime's own initializer override comes too late: its layout
//! optimisation has already repacked the file's conv weights by then.)

use std::path::{Path, PathBuf};

use tch::{Kind, Tensor};

use rpf_engines::onnx_protobuf::{self as protobuf, put_len, put_varint};

use super::Extractor;

#[derive(Debug, thiserror::Error)]
pub enum FramePathError {
    #[error("{path}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The file is not the feature-map model this extractor fits.
    #[error("{path}: {reason}")]
    Model { path: String, reason: String },
    #[error("{path}: not a loadable ONNX model")]
    Load {
        path: String,
        #[source]
        source: ort::Error,
    },
    /// ONNX Runtime could not be loaded at all.
    #[error("ONNX Runtime")]
    Environment(#[source] rpf_engines::EngineError),
    #[error("ONNX Runtime")]
    Runtime(#[from] ort::Error),
    #[error("libtorch")]
    Tensor(#[from] tch::TchError),
}

/// One Conv node of the graph: its weight and (optional) bias initializer names and the weight's shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvNode {
    pub weight: String,
    pub bias: Option<String>,
    pub weight_dims: Vec<i64>,
}

// --- reading the graph: protobuf's wire format from `rpf_engines::onnx_protobuf` ---

/// A field as (number, payload of a length-delimited field, value of a varint); the other
/// of the two is empty / 0.
type FieldValue<'a> = (u64, &'a [u8], u64);

/// Each field of a message, in order.
fn fields(b: &[u8]) -> Result<Vec<FieldValue<'_>>, String> {
    protobuf::fields(b)
        .map_err(|e| e.to_string())?
        .into_iter()
        .map(|f| match f.wire {
            0 => Ok((f.number, &[][..], protobuf::varint(f.value, &mut 0).map_err(|e| e.to_string())?)),
            protobuf::LEN => Ok((f.number, f.value, 0)),
            _ => Ok((f.number, &[][..], 0)),
        })
        .collect()
}

/// The parsed graph: Conv nodes in order, and where each initializer's raw
/// little-endian data sits in the file's bytes.
pub struct ConvGraph {
    pub bytes: Vec<u8>,
    pub convs: Vec<ConvNode>,
    pub raw_data: std::collections::HashMap<String, std::ops::Range<usize>>,
}

/// Conv nodes of an ONNX model in graph order.
pub fn conv_nodes(path: &Path) -> Result<Vec<ConvNode>, FramePathError> {
    Ok(read_graph(path)?.convs)
}

pub fn read_graph(path: &Path) -> Result<ConvGraph, FramePathError> {
    let err = |reason: String| FramePathError::Model { path: path.display().to_string(), reason };
    let bytes = std::fs::read(path).map_err(|source| FramePathError::Read { path: path.display().to_string(), source })?;
    let base = bytes.as_ptr() as usize;
    let mut raw_data = std::collections::HashMap::new();
    let mut graph = None;
    for (num, payload, _) in fields(&bytes).map_err(err)? {
        if num == 7 {
            graph = Some(payload);
        }
    }
    let graph = graph.ok_or_else(|| err("no graph".into()))?;
    let mut dims = std::collections::HashMap::new();
    let mut nodes: Vec<(String, Vec<String>)> = Vec::new();
    for (num, payload, _) in fields(graph).map_err(err)? {
        match num {
            1 => {
                let (mut op, mut inputs) = (String::new(), Vec::new());
                for (f, p, _) in fields(payload).map_err(err)? {
                    match f {
                        1 => inputs.push(String::from_utf8_lossy(p).into_owned()),
                        4 => op = String::from_utf8_lossy(p).into_owned(),
                        _ => {}
                    }
                }
                nodes.push((op, inputs));
            }
            5 => {
                let (mut name, mut d, mut raw) = (String::new(), Vec::new(), None);
                for (f, p, v) in fields(payload).map_err(err)? {
                    match f {
                        // raw_data: where it lies in the file (a length-delimited field, so inside `bytes`).
                        9 if !p.is_empty() => {
                            let start = (p.as_ptr() as usize).checked_sub(base).ok_or_else(|| err("raw_data outside the file".into()))?;
                            raw = Some(start..start + p.len());
                        }
                        1 if p.is_empty() => d.push(v as i64),
                        1 => {
                            let mut at = 0;
                            while at < p.len() {
                                d.push(protobuf::varint(p, &mut at).map_err(|e| err(e.to_string()))? as i64);
                            }
                        }
                        8 => name = String::from_utf8_lossy(p).into_owned(),
                        _ => {}
                    }
                }
                if let Some(r) = raw {
                    raw_data.insert(name.clone(), r);
                }
                dims.insert(name, d);
            }
            _ => {}
        }
    }
    let convs = nodes
        .into_iter()
        .filter(|(op, _)| op == "Conv")
        .map(|(_, inputs)| match inputs.get(1) {
            Some(w) => Ok(ConvNode { weight_dims: dims.get(w).cloned().unwrap_or_default(), weight: w.clone(), bias: inputs.get(2).cloned() }),
            None => Err(err(format!("a Conv node has {} input(s), no weight", inputs.len()))),
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ConvGraph { bytes, convs, raw_data })
}

/// What a Conv node's initializers are made from.
#[derive(Debug, Clone, PartialEq)]
pub enum ConvSource {
    /// A conv that kept its name in the export (no BatchNorm after it).
    Named { weight: String, bias: Option<String> },
    /// conv `conv` (no bias) followed by BatchNorm `bn`, folded.
    Folded { conv: String, bn: String },
}

/// Initializer name → the libtorch variables it comes from, for every Conv node.
pub fn map_convs(nodes: &[ConvNode], extractor: &Extractor, prefix: &str) -> Result<Vec<(ConvNode, ConvSource)>, String> {
    let vars = extractor.vs.variables();
    let mut folded = extractor.folded_layers().into_iter();
    let mut out = Vec::new();
    for n in nodes {
        let own = n.weight.strip_prefix(prefix).unwrap_or(&n.weight);
        let source = if vars.contains_key(own) {
            ConvSource::Named { weight: own.to_string(), bias: n.bias.as_ref().map(|b| b.strip_prefix(prefix).unwrap_or(b).to_string()) }
        } else {
            let (conv, bn) = folded.next().ok_or_else(|| format!("more folded convs in the graph than in the network ({})", n.weight))?;
            ConvSource::Folded { conv, bn }
        };
        let w = match &source {
            ConvSource::Named { weight, .. } => weight.clone(),
            ConvSource::Folded { conv, .. } => format!("{conv}.weight"),
        };
        let shape = vars.get(&w).ok_or_else(|| format!("the network has no {w}"))?.size();
        if shape != n.weight_dims {
            return Err(format!("{} has shape {:?} in the graph but {w} is {shape:?}", n.weight, n.weight_dims));
        }
        out.push((n.clone(), source));
    }
    if let Some((conv, _)) = folded.next() {
        return Err(format!("the graph has fewer folded convs than the network ({conv} unmatched)"));
    }
    Ok(out)
}

/// BatchNorm folded into the conv before it: w·γ/√(σ²+ε), β − μ·γ/√(σ²+ε).
pub fn fold(weight: &Tensor, gamma: &Tensor, beta: &Tensor, mean: &Tensor, var: &Tensor, eps: f64) -> (Tensor, Tensor) {
    let scale = gamma / (var + eps).sqrt();
    let w = weight * scale.view([-1, 1, 1, 1]);
    let b = beta - mean * &scale;
    (w.to_kind(Kind::Float).contiguous(), b.to_kind(Kind::Float).contiguous())
}

/// An ONNX Runtime session of the feature-map graph with the extractor's current
/// weights, or of one part of it ([`split_model`]): it runs its one input to its first output.
pub struct OnnxFramePath {
    pub session: ort::session::Session,
    model: PathBuf,
    input: String,
}

// --- cutting the graph in two: the frozen stages (head) and the trainable ones (tail) ---

/// A ValueInfoProto: a float tensor `[batch, dims…]`, or of unknown shape.
fn float_tensor_info(name: &str, dims: Option<&[i64]>) -> Vec<u8> {
    let mut shape = Vec::new();
    let mut batch = Vec::new();
    put_len(&mut batch, 2, b"batch"); // Dimension.dim_param
    put_len(&mut shape, 1, &batch);
    for d in dims.unwrap_or_default() {
        let mut dim = Vec::new();
        put_varint(&mut dim, 1 << 3); // Dimension.dim_value
        put_varint(&mut dim, *d as u64);
        put_len(&mut shape, 1, &dim);
    }
    let mut tensor = Vec::new();
    put_varint(&mut tensor, 1 << 3); // elem_type
    put_varint(&mut tensor, 1); // FLOAT
    if dims.is_some() {
        put_len(&mut tensor, 2, &shape);
    }
    let mut ty = Vec::new();
    put_len(&mut ty, 1, &tensor); // TypeProto.tensor_type
    let mut info = Vec::new();
    put_len(&mut info, 1, name.as_bytes());
    put_len(&mut info, 2, &ty);
    info
}

/// The feature-map model cut before the first node of a stage.
#[derive(Debug, Clone)]
pub struct SplitModel {
    /// `images` → the boundary tensor: the stages before the cut.
    pub head: Vec<u8>,
    /// The boundary tensor → `featuremap`: the stage of the cut and those after it.
    pub tail: Vec<u8>,
    /// The boundary tensor's name: the tail's input.
    pub boundary: String,
}

/// Cuts a feature-map model (the export's bytes, patched or not) before the
/// first node named under `/{stage}/` (torchreid's export names nodes by module,
/// e.g. `/conv3/conv3.0/conv1/conv/Conv`). The trainer never changes the stages
/// before its first trainable one, so their output can be computed once per
/// patch and the tail alone run again for each new weight version (README,
/// "Adopting a version from cached frozen stages"). `boundary_dims`: the
/// boundary tensor's dims after the batch (e.g. `[64, 32, 16]`), its declared
/// shape in both parts: ONNX Runtime plans the tail's layout from it (the tail
/// ran 1.7× slower without it). `None` declares no shape (to find it out from the head).
/// The graph must be a chain at the cut: no tail node may read a head tensor
/// other than the boundary.
pub fn split_model(model: &Path, bytes: &[u8], stage: &str, boundary_dims: Option<&[i64]>) -> Result<SplitModel, FramePathError> {
    let err = |reason: String| FramePathError::Model { path: model.display().to_string(), reason };
    struct Node<'a> {
        raw: &'a [u8],
        name: String,
        inputs: Vec<String>,
        outputs: Vec<String>,
    }
    let mut model_fields: Vec<(u64, &[u8])> = Vec::new();
    let (mut graph, mut ir) = (None, None);
    for (num, payload, v) in fields(bytes).map_err(err)? {
        match num {
            7 => graph = Some(payload),
            // The varints (ir_version, model_version): ir_version is written again below.
            1 => ir = Some(v),
            5 => {}
            _ => model_fields.push((num, payload)),
        }
    }
    let graph = graph.ok_or_else(|| err("no graph".into()))?;
    let ir = ir.ok_or_else(|| err("no ir_version".into()))?;
    let (mut nodes, mut initializers, mut inputs, mut outputs, mut rest) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (num, payload, _) in fields(graph).map_err(err)? {
        match num {
            1 => {
                let mut node = Node { raw: payload, name: String::new(), inputs: vec![], outputs: vec![] };
                for (f, p, _) in fields(payload).map_err(err)? {
                    match f {
                        1 => node.inputs.push(String::from_utf8_lossy(p).into_owned()),
                        2 => node.outputs.push(String::from_utf8_lossy(p).into_owned()),
                        3 => node.name = String::from_utf8_lossy(p).into_owned(),
                        _ => {}
                    }
                }
                nodes.push(node);
            }
            5 => {
                let mut name = String::new();
                for (f, p, _) in fields(payload).map_err(err)? {
                    if f == 8 {
                        name = String::from_utf8_lossy(p).into_owned();
                    }
                }
                initializers.push((name, payload));
            }
            11 => inputs.push(payload),
            12 => outputs.push(payload),
            // value_info (13) is left out: it would name tensors of the other part.
            13 => {}
            _ => rest.push((num, payload)),
        }
    }
    let prefix = format!("/{stage}/");
    let cut = nodes.iter().position(|n| n.name.starts_with(&prefix)).ok_or_else(|| err(format!("no node of stage {stage} (named {prefix}…)")))?;
    let boundary = nodes[cut].inputs.first().cloned().ok_or_else(|| err(format!("{} has no input", nodes[cut].name)))?;
    let init_names: std::collections::HashSet<&str> = initializers.iter().map(|(n, _)| n.as_str()).collect();
    let mut known: std::collections::HashSet<&str> = [boundary.as_str(), ""].into();
    for n in &nodes[cut..] {
        if let Some(i) = n.inputs.iter().find(|i| !known.contains(i.as_str()) && !init_names.contains(i.as_str())) {
            return Err(err(format!("not a chain at stage {stage}: {} reads {i} from before the cut", n.name)));
        }
        known.extend(n.outputs.iter().map(|o| o.as_str()));
    }
    let part = |nodes: &[Node], input: Vec<u8>, output: Vec<u8>| -> Vec<u8> {
        let used: std::collections::HashSet<&str> = nodes.iter().flat_map(|n| n.inputs.iter().map(|i| i.as_str())).collect();
        let mut g = Vec::new();
        for n in nodes {
            put_len(&mut g, 1, n.raw);
        }
        for (num, payload) in &rest {
            put_len(&mut g, *num, payload);
        }
        for (name, payload) in &initializers {
            if used.contains(name.as_str()) {
                put_len(&mut g, 5, payload);
            }
        }
        put_len(&mut g, 11, &input);
        put_len(&mut g, 12, &output);
        let mut m = Vec::new();
        for (num, payload) in &model_fields {
            put_len(&mut m, *num, payload);
        }
        put_len(&mut m, 7, &g);
        m
    };
    let (input, output) = match (inputs.first(), outputs.first()) {
        (Some(i), Some(o)) if inputs.len() == 1 && outputs.len() == 1 => (i.to_vec(), o.to_vec()),
        _ => return Err(err(format!("{} graph inputs and {} outputs; the feature-map model has one of each", inputs.len(), outputs.len()))),
    };
    let info = float_tensor_info(&boundary, boundary_dims);
    let (mut head, mut tail) = (part(&nodes[..cut], input, info.clone()), part(&nodes[cut..], info, output));
    for m in [&mut head, &mut tail] {
        let mut v = Vec::new();
        put_varint(&mut v, 1 << 3);
        put_varint(&mut v, ir);
        v.append(m);
        *m = v;
    }
    Ok(SplitModel { head, tail, boundary })
}

/// The model's bytes with every conv initializer overwritten by the values
/// folded from `extractor` (same shapes, so the same lengths): every graph
/// optimisation of the session then sees them. Fast (a few ms); the session
/// itself is made by [`OnnxFramePath::from_bytes`].
pub fn patched_model(model: &Path, graph: &ConvGraph, extractor: &Extractor) -> Result<Vec<u8>, FramePathError> {
    let model_err = |reason: String| FramePathError::Model { path: model.display().to_string(), reason };
    let mapping = map_convs(&graph.convs, extractor, "m.").map_err(model_err)?;
    let mut bytes = graph.bytes.clone();
    let vars = extractor.vs.variables();
    let mut values: Vec<(String, Tensor)> = Vec::new();
    tch::no_grad(|| {
        for (node, source) in &mapping {
            match source {
                ConvSource::Named { weight, bias } => {
                    values.push((node.weight.clone(), vars[weight].shallow_clone()));
                    if let (Some(name), Some(b)) = (&node.bias, bias) {
                        values.push((name.clone(), vars[b].shallow_clone()));
                    }
                }
                ConvSource::Folded { conv, bn } => {
                    let g = |s: &str| vars[&format!("{bn}.{s}")].shallow_clone();
                    let (w, b) = fold(&vars[&format!("{conv}.weight")], &g("weight"), &g("bias"), &g("running_mean"), &g("running_var"), 1e-5);
                    values.push((node.weight.clone(), w));
                    if let Some(name) = &node.bias {
                        values.push((name.clone(), b));
                    }
                }
            }
        }
    });
    // The new values go straight into the model's bytes (same shapes, so the
    // same lengths): every graph optimisation then sees them.
    for (name, t) in &values {
        let range = graph.raw_data.get(name).ok_or_else(|| model_err(format!("initializer {name} has no raw data")))?;
        let t = t.detach().to_kind(Kind::Float).to_device(tch::Device::Cpu).contiguous();
        let data: Vec<f32> = Vec::<f32>::try_from(t.flatten(0, -1))?;
        if data.len() * 4 != range.len() {
            return Err(model_err(format!("initializer {name} holds {} bytes, the network's tensor {}", range.len(), data.len() * 4)));
        }
        for (dst, v) in bytes[range.clone()].chunks_exact_mut(4).zip(&data) {
            dst.copy_from_slice(&v.to_le_bytes());
        }
    }
    Ok(bytes)
}

impl OnnxFramePath {
    pub fn build(model: &Path, extractor: &Extractor, threads: usize) -> Result<OnnxFramePath, FramePathError> {
        let graph = read_graph(model)?;
        let bytes = patched_model(model, &graph, extractor)?;
        OnnxFramePath::from_bytes(model, &bytes, threads)
    }

    /// A session of patched model bytes (the slow part: run it off the frame path).
    pub fn from_bytes(model: &Path, bytes: &[u8], threads: usize) -> Result<OnnxFramePath, FramePathError> {
        let env = rpf_engines::onnx::environment().map_err(FramePathError::Environment)?;
        let builder = ort::session::Session::builder(env)?.with_intra_threads(threads).map_err(ort::Error::from)?;
        let mut builder = builder.with_intra_op_spinning(false).map_err(ort::Error::from)?;
        let session = builder.commit_from_memory(bytes).map_err(|source| FramePathError::Load { path: model.display().to_string(), source })?;
        Ok(OnnxFramePath { session, model: model.to_path_buf(), input: "images".into() })
    }

    /// A session of one part of a [`split_model`]: `input` is the name of the part's input.
    pub fn part_from_bytes(model: &Path, bytes: &[u8], threads: usize, input: &str) -> Result<OnnxFramePath, FramePathError> {
        Ok(OnnxFramePath { input: input.to_string(), ..OnnxFramePath::from_bytes(model, bytes, threads)? })
    }

    pub fn model(&self) -> &Path {
        &self.model
    }

    /// Feature map `[B, C, H, W]` of normalised images `[B, 3, H, W]` (a head part:
    /// its boundary tensor; a tail part: the feature map of boundary tensors).
    pub fn featuremap(&mut self, x: &Tensor) -> Result<Tensor, FramePathError> {
        let x = x.to_kind(Kind::Float).to_device(tch::Device::Cpu).contiguous();
        let shape: Vec<usize> = x.size().iter().map(|d| *d as usize).collect();
        let data: Vec<f32> = Vec::<f32>::try_from(x.flatten(0, -1))?;
        let input = ort::value::Tensor::from_array((shape, data))?;
        let out = self.session.run(ort::inputs![self.input.as_str() => input])?;
        let (shape, data) = out[0].try_extract_tensor::<f32>()?;
        let dims: Vec<i64> = shape.iter().copied().collect();
        Ok(Tensor::from_slice(data).view(dims.as_slice()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> std::path::PathBuf {
        std::env::var_os("RPF_SHARED").map(Into::into).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
    }

    /// The reader walks untrusted bytes (a model file): it must return an
    /// error, never panic, whatever they are. Random bytes, and the real
    /// frame-path model truncated and with bytes flipped.
    #[test]
    fn the_graph_reader_never_panics_on_corrupt_models() {
        let real = std::fs::read(shared().join("models/osnet_x0_25_market1501_featuremap.onnx")).expect("the shared frame-path model");
        let dir = std::env::temp_dir().join(format!("rpf-onnx-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.onnx");
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut ok, mut errors) = (0, 0);
        for i in 0..300 {
            let bytes: Vec<u8> = match i % 3 {
                0 => (0..(next() % 4096) as usize).map(|_| next() as u8).collect(),
                1 => real[..(next() as usize % real.len())].to_vec(),
                _ => {
                    let mut b = real.clone();
                    for _ in 0..1 + next() % 8 {
                        let at = next() as usize % b.len();
                        b[at] = next() as u8;
                    }
                    b
                }
            };
            std::fs::write(&path, &bytes).unwrap();
            match read_graph(&path) {
                Ok(_) => ok += 1,
                Err(FramePathError::Model { path: p, .. }) => {
                    assert!(p.ends_with("m.onnx"), "the error names the file: {p}");
                    errors += 1
                }
                Err(e) => panic!("unexpected error kind: {e}"),
            }
        }
        std::fs::remove_dir_all(&dir).ok();
        assert!(errors > 50, "most corruptions are caught ({ok} read, {errors} refused)");
        assert!(read_graph(&shared().join("models/osnet_x0_25_market1501_featuremap.onnx")).is_ok_and(|g| !g.convs.is_empty()));
    }

    #[test]
    fn a_conv_without_a_weight_is_an_error_not_a_panic() {
        // ModelProto { graph (7): GraphProto { node (1): NodeProto { input (1): "x", op_type (4): "Conv" } } }
        let node = [&[10u8, 1, b'x', 34, 4][..], b"Conv"].concat();
        let graph = [&[10u8, node.len() as u8][..], &node].concat();
        let model = [&[58u8, graph.len() as u8][..], &graph].concat();
        let path = std::env::temp_dir().join(format!("rpf-onnx-conv-{}.onnx", std::process::id()));
        std::fs::write(&path, model).unwrap();
        let e = read_graph(&path).err().expect("a Conv node without a weight input is refused");
        std::fs::remove_file(&path).ok();
        assert!(e.to_string().contains("no weight") && e.to_string().contains("rpf-onnx-conv"), "{e}");
    }
}
