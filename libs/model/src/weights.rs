//! The extractor's tensors on the wire: the trainer exports its trainable
//! tensors as `ModelWeights`, the reid service checks and applies them. Both
//! sides use these functions, so the format has one definition.

use rpf_proto::{ModelWeights, NamedTensor, TensorDtype};
use tch::{Device, Kind, Tensor};

use super::Extractor;

/// A tensor as little-endian f32 bytes.
pub fn to_named(name: &str, t: &Tensor) -> NamedTensor {
    let t = t.detach().to_kind(Kind::Float).to_device(Device::Cpu).contiguous();
    let values: Vec<f32> = Vec::<f32>::try_from(t.flatten(0, -1)).expect("a float tensor");
    NamedTensor { name: name.to_string(), shape: t.size(), dtype: TensorDtype::F32, data: values.iter().flat_map(|v| v.to_le_bytes()).collect() }
}

/// Why weights do not fit this extractor (nothing was changed).
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("architecture {got:?}, this model is {expected:?}")]
    Architecture { got: String, expected: String },
    #[error(transparent)]
    Integrity(#[from] rpf_proto::WeightsIntegrityError),
    #[error("unknown tensor {0}")]
    UnknownTensor(String),
    #[error("tensor {tensor} has shape {got:?}, the model's is {expected:?}")]
    Shape { tensor: String, got: Vec<i64>, expected: Vec<i64> },
}

/// The tensor of a `NamedTensor` (CPU), or why its bytes do not match its shape.
pub fn from_named(t: &NamedTensor) -> Result<Tensor, WeightsError> {
    t.check_size()?;
    let values: Vec<f32> = t.data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Ok(Tensor::from_slice(&values).view(t.shape.as_slice()))
}

/// The variables from stage `from_stage` on, as a checksummed `ModelWeights`.
pub fn export(extractor: &Extractor, from_stage: &str, version: u64) -> ModelWeights {
    let vars = extractor.vs.variables();
    let tensors = extractor.variables_from(from_stage).into_iter().map(|name| to_named(&name, &vars[&name])).collect();
    ModelWeights::checksummed(version, extractor.architecture.name(), tensors)
}

/// Checks architecture, checksum, names and shapes, then copies every tensor
/// in. On any error nothing is changed and the reason is returned.
pub fn apply(extractor: &mut Extractor, w: &ModelWeights) -> Result<(), WeightsError> {
    if w.architecture != extractor.architecture.name() {
        return Err(WeightsError::Architecture { got: w.architecture.clone(), expected: extractor.architecture.name().to_string() });
    }
    w.verify()?;
    let vars = extractor.vs.variables();
    let mut updates = Vec::with_capacity(w.tensors.len());
    for t in &w.tensors {
        let Some(var) = vars.get(&t.name) else { return Err(WeightsError::UnknownTensor(t.name.clone())) };
        if var.size() != t.shape {
            return Err(WeightsError::Shape { tensor: t.name.clone(), got: t.shape.clone(), expected: var.size() });
        }
        updates.push((var, from_named(t)?));
    }
    tch::no_grad(|| {
        for (var, value) in &updates {
            let mut var = var.shallow_clone();
            var.copy_(&value.to_device(var.device()).to_kind(var.kind()));
        }
    });
    Ok(())
}
