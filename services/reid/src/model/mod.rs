//! The feature extractor that learns online — defined once, here, for both the
//! reid service (inference) and the trainer (training).
//!
//! - [`osnet`]: OSNet (x0_25 by default), tensor names as torchreid's `osnet.py`,
//!   so `osnet_x0_25_market1501.safetensors` loads by name;
//! - [`resnet`]: ResNet18, tensor names as torchvision's, for users who bring weights;
//! - [`preprocess`]: RGB patches → normalised NCHW tensors (ImageNet mean/std).

pub mod osnet;
pub mod preprocess;
pub mod resnet;

use std::path::Path;

use tch::{nn, Device, Tensor};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Architecture {
    OsNetX0_25,
    ResNet18,
}

impl Architecture {
    pub fn parse(name: &str) -> Result<Architecture, ModelError> {
        match name {
            "osnet_x0_25" => Ok(Architecture::OsNetX0_25),
            "resnet18" => Ok(Architecture::ResNet18),
            other => Err(ModelError::Architecture(other.to_string())),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Architecture::OsNetX0_25 => "osnet_x0_25",
            Architecture::ResNet18 => "resnet18",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("unknown backbone {0:?}: expected osnet_x0_25 or resnet18")]
    Architecture(String),
    #[error("weights {path}: {reason}")]
    Weights { path: String, reason: String },
}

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
        self.vs.load(path).map_err(|e| err(e.to_string()))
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
        match &self.net {
            Net::OsNet(n) => n.featuremap(x, train),
            Net::ResNet(n) => n.featuremap(x, train),
        }
    }

    /// The global embedding of a feature map (OSNet: pooled then `fc`; ResNet: pooled).
    pub fn global(&self, fmap: &Tensor, train: bool) -> Tensor {
        match &self.net {
            Net::OsNet(n) => n.global(fmap, train),
            Net::ResNet(_) => fmap.adaptive_avg_pool2d([1, 1]).flatten(1, -1),
        }
    }

    /// Names of the variables from stage `from` on (e.g. "conv3" for OSNet, "layer3" for ResNet18).
    pub fn variables_from(&self, from: &str) -> Vec<String> {
        let order: &[&str] = match self.architecture {
            Architecture::OsNetX0_25 => &["conv1", "conv2", "conv3", "conv4", "conv5", "fc"],
            Architecture::ResNet18 => &["conv1", "bn1", "layer1", "layer2", "layer3", "layer4"],
        };
        let Some(start) = order.iter().position(|s| *s == from) else { return vec![] };
        let stages = &order[start..];
        let mut names: Vec<String> =
            self.vs.variables().into_keys().filter(|n| stages.iter().any(|s| n.split('.').next() == Some(s))).collect();
        names.sort();
        names
    }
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
    fn missing_weights_name_the_file() {
        let mut e = Extractor::new(Architecture::OsNetX0_25, Device::Cpu);
        let err = e.load(Path::new("/no/osnet.safetensors")).unwrap_err().to_string();
        assert!(err.contains("/no/osnet.safetensors") && err.contains("not found"), "{err}");
        assert!(Architecture::parse("vgg").unwrap_err().to_string().contains("vgg"));
    }
}
