//! The feature extractor that learns online — defined once, here, for both the
//! reid service (inference) and the trainer (training).
//!
//! - [`osnet`]: OSNet (x0_25 by default), tensor names as torchreid's `osnet.py`,
//!   so `osnet_x0_25_market1501.safetensors` loads by name;
//! - [`resnet`]: ResNet18, tensor names as torchvision's, for users who bring weights;
//! - [`preprocess`]: RGB patches → normalised NCHW tensors (ImageNet mean/std);
//! - [`weights`]: tensors as `ModelWeights` on the wire, checked before they are applied;
//! - [`part_features`]: the paper's part features, pooled from the feature map by body part;
//! - [`mixed_precision`]: bf16 products on fp32 weights, for the trainer's steps;
//! - [`onnx_frame_path`]: reid's frame path, the OSNet export's graph with these weights folded in;
//! - [`ModelSpec`]: which extractor, which weights, what patch size (the `[reid]` keys both read).

pub mod mixed_precision;
pub mod onnx_frame_path;
pub mod osnet;
pub mod part_features;
pub mod preprocess;
pub mod resnet;
pub mod weights;

use std::path::Path;

use tch::{nn, Device, Tensor};

/// The extractor both reid and the trainer build: read from the `[reid]`
/// section (its other keys are reid's own and ignored here), so the two can
/// never disagree about the model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ModelSpec {
    /// `osnet_x0_25` or `resnet18`.
    pub backbone: Architecture,
    /// Pretrained weights (safetensors, torchreid tensor names).
    pub weights: String,
    pub patch_width: u32,
    pub patch_height: u32,
    /// How part features weigh the feature map's columns (`[reid] part_pooling`).
    pub part_pooling: part_features::PartPooling,
}

impl Default for ModelSpec {
    fn default() -> Self {
        ModelSpec {
            backbone: Architecture::OsNetX0_25,
            weights: "../shared/models/osnet_x0_25_market1501.safetensors".into(),
            patch_width: 128,
            patch_height: 256,
            part_pooling: part_features::PartPooling::Uniform,
        }
    }
}

rpf_proto::named_enum! {
    /// `[reid] backbone`; its name also goes with the weights on the wire.
    pub enum Architecture ("backbone") {
        OsNetX0_25 = "osnet_x0_25",
        ResNet18 = "resnet18",
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("weights {path}: {reason}")]
    Weights { path: String, reason: String },
    #[error("weights {path}: libtorch could not load them")]
    Load {
        path: String,
        #[source]
        source: tch::TchError,
    },
}

#[allow(clippy::large_enum_variant)] // one per extractor, built once
enum Net {
    OsNet(osnet::OsNet),
    ResNet(resnet::ResNet18),
}

/// A backbone and its variables.
pub struct Extractor {
    pub vs: nn::VarStore,
    net: Net,
    pub architecture: Architecture,
}

impl Extractor {
    /// A freshly initialised network on `device`.
    pub fn new(architecture: Architecture, device: Device) -> Extractor {
        let vs = nn::VarStore::new(device);
        let net = match architecture {
            Architecture::OsNetX0_25 => Net::OsNet(osnet::OsNet::x0_25(&vs.root())),
            Architecture::ResNet18 => Net::ResNet(resnet::ResNet18::new(&vs.root())),
        };
        Extractor { vs, net, architecture }
    }

    /// Loads every variable by name from a safetensors (or .pt) file; extra
    /// entries in the file (e.g. a classifier head) are ignored.
    pub fn load(&mut self, path: &Path) -> Result<(), ModelError> {
        let err = |reason: String| ModelError::Weights { path: path.display().to_string(), reason };
        if !path.is_file() {
            return Err(err("file not found".into()));
        }
        self.vs.load(path).map_err(|source| ModelError::Load { path: path.display().to_string(), source })
    }

    /// Stores every 4-d variable (the conv weights) channels-last (NHWC). On
    /// CPU oneDNN runs OSNet's 1×1 and depth-wise convs faster in that layout
    /// (training step at batch 64: ≈1.3×, see `rpf bench trainer`); the values
    /// and their names are unchanged, so loading, export and apply work as before.
    pub fn use_channels_last(&mut self) {
        tch::no_grad(|| {
            for (_, mut v) in self.vs.variables() {
                if v.dim() == 4 {
                    let nhwc = channels_last(&v.detach());
                    v.set_data(&nhwc);
                }
            }
        });
    }

    /// Channels of the feature map.
    pub fn channels(&self) -> i64 {
        match &self.net {
            Net::OsNet(n) => n.channels(),
            Net::ResNet(_) => 512,
        }
    }

    /// Feature map `[B, C, H, W]` of normalised images `[B, 3, 256, 128]`.
    pub fn featuremap(&self, x: &Tensor, train: bool) -> Tensor {
        self.forward_stages(x, 0, self.stages().len(), train)
    }

    /// The backbone's stages in forward order (OSNet: conv1…conv5; ResNet18: conv1, layer1…layer4).
    pub fn stages(&self) -> &'static [&'static str] {
        match &self.net {
            Net::OsNet(_) => &osnet::OsNet::STAGES,
            Net::ResNet(_) => &resnet::ResNet18::STAGES,
        }
    }

    /// Index of a stage by name, e.g. "conv3".
    pub fn stage_index(&self, name: &str) -> Option<usize> {
        self.stages().iter().position(|s| *s == name)
    }

    /// Runs stages `from..to`: the trainer computes the frozen stages once per
    /// sample and only the trainable ones per step.
    pub fn forward_stages(&self, x: &Tensor, from: usize, to: usize, train: bool) -> Tensor {
        match &self.net {
            Net::OsNet(n) => n.forward_stages(x, from, to, train),
            Net::ResNet(n) => n.forward_stages(x, from, to, train),
        }
    }

    /// The global embedding of a feature map (OSNet: pooled then `fc`; ResNet: pooled).
    pub fn global(&self, fmap: &Tensor, train: bool) -> Tensor {
        match &self.net {
            Net::OsNet(n) => n.global(fmap, train),
            Net::ResNet(_) => fmap.adaptive_avg_pool2d([1, 1]).flatten(1, -1),
        }
    }

    /// (conv, BatchNorm) name prefixes in forward order, for the ONNX frame path
    /// (OSNet only: there is no ONNX export of the ResNet18 here).
    pub fn folded_layers(&self) -> Vec<(String, String)> {
        match &self.net {
            Net::OsNet(n) => n.folded_layers(),
            Net::ResNet(_) => vec![],
        }
    }

    /// Size of [`Extractor::global`]'s embedding.
    pub fn global_dim(&self) -> i64 {
        match &self.net {
            Net::OsNet(_) => 512,
            Net::ResNet(_) => 512,
        }
    }

    /// Names of the variables from stage `from` on (e.g. "conv3" for OSNet, "layer3"
    /// for ResNet18), including OSNet's embedding head `fc`; empty for an unknown stage.
    pub fn variables_from(&self, from: &str) -> Vec<String> {
        let Some(start) = self.stage_index(from) else { return vec![] };
        let mut prefixes: Vec<&str> = self.stages()[start..].to_vec();
        match self.architecture {
            Architecture::OsNetX0_25 => prefixes.push("fc"),
            Architecture::ResNet18 if start == 0 => prefixes.push("bn1"),
            Architecture::ResNet18 => {}
        }
        let mut names: Vec<String> = self.vs.variables().into_keys().filter(|n| n.split('.').next().is_some_and(|p| prefixes.contains(&p))).collect();
        names.sort();
        names
    }
}

/// The same `[N, C, H, W]` tensor with channels-last strides.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_backbones_give_the_documented_feature_maps() {
        let x = Tensor::randn([2, 3, 256, 128], (tch::Kind::Float, Device::Cpu));
        let osnet = Extractor::new(Architecture::OsNetX0_25, Device::Cpu);
        let f = tch::no_grad(|| osnet.featuremap(&x, false));
        assert_eq!(f.size(), [2, 128, 16, 8]);
        assert_eq!(tch::no_grad(|| osnet.global(&f, false)).size(), [2, 512]);
        let resnet = Extractor::new(Architecture::ResNet18, Device::Cpu);
        let f = tch::no_grad(|| resnet.featuremap(&x, false));
        assert_eq!(f.size(), [2, 512, 8, 4]);
        assert_eq!(resnet.channels(), 512);
        // torchvision names, so user weights load by name.
        let names = resnet.vs.variables();
        for n in ["conv1.weight", "bn1.running_var", "layer2.0.downsample.0.weight", "layer4.1.bn2.weight"] {
            assert!(names.contains_key(n), "{n}");
        }
        assert!(resnet.variables_from("layer3").iter().all(|n| n.starts_with("layer3") || n.starts_with("layer4")));
        assert!(osnet.variables_from("conv3").iter().any(|n| n == "conv3.0.conv1.conv.weight"));
        assert!(!osnet.variables_from("conv3").iter().any(|n| n.starts_with("conv2")));
    }

    #[test]
    fn channels_last_changes_the_layout_not_the_result() {
        tch::manual_seed(3);
        let x = Tensor::randn([2, 3, 256, 128], (tch::Kind::Float, Device::Cpu));
        let mut e = Extractor::new(Architecture::OsNetX0_25, Device::Cpu);
        let before = tch::no_grad(|| e.featuremap(&x, false));
        e.use_channels_last();
        let w = &e.vs.variables()["conv1.conv.weight"];
        assert!(!w.is_contiguous(), "stored NHWC");
        let after = tch::no_grad(|| e.featuremap(&channels_last(&x), false));
        let d = (before - after).abs().max().double_value(&[]);
        assert!(d < 1e-4, "{d}");
    }

    #[test]
    fn missing_weights_name_the_file() {
        let mut e = Extractor::new(Architecture::OsNetX0_25, Device::Cpu);
        let err = e.load(Path::new("/no/osnet.safetensors")).unwrap_err().to_string();
        assert!(err.contains("/no/osnet.safetensors") && err.contains("not found"), "{err}");
        // An unknown backbone is refused where the config is read, by name.
        let err = toml::from_str::<ModelSpec>("backbone = \"vgg\"").unwrap_err().to_string();
        assert!(err.contains("vgg") && err.contains("osnet_x0_25"), "{err}");
    }
}
