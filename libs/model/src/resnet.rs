//! ResNet18 with torchvision's tensor names (`conv1`, `bn1`, `layer1.0.conv1`, …),
//! cut after `layer4`: a [B, 512, 8, 4] feature map at 256×128 input.

use tch::nn::{self, ModuleT};
use tch::Tensor;

use crate::mixed_precision::Conv2d;

fn conv(p: nn::Path, cin: i64, cout: i64, k: i64, stride: i64, padding: i64) -> Conv2d {
    Conv2d::new(p, cin, cout, k, stride, padding, 1, false)
}

#[derive(Debug)]
struct BasicBlock {
    conv1: Conv2d,
    bn1: nn::BatchNorm,
    conv2: Conv2d,
    bn2: nn::BatchNorm,
    downsample: Option<(Conv2d, nn::BatchNorm)>,
}

impl BasicBlock {
    fn new(p: &nn::Path, cin: i64, cout: i64, stride: i64) -> Self {
        BasicBlock {
            conv1: conv(p / "conv1", cin, cout, 3, stride, 1),
            bn1: nn::batch_norm2d(p / "bn1", cout, Default::default()),
            conv2: conv(p / "conv2", cout, cout, 3, 1, 1),
            bn2: nn::batch_norm2d(p / "bn2", cout, Default::default()),
            downsample: (stride != 1 || cin != cout).then(|| {
                let d = p / "downsample";
                (conv(&d / 0, cin, cout, 1, stride, 0), nn::batch_norm2d(&d / 1, cout, Default::default()))
            }),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let y = self.bn1.forward_t(&self.conv1.forward(x), train).relu();
        let y = self.bn2.forward_t(&self.conv2.forward(&y), train);
        let identity = match &self.downsample {
            Some((c, b)) => b.forward_t(&c.forward(x), train),
            None => x.shallow_clone(),
        };
        (y + identity).relu()
    }
}

#[derive(Debug)]
pub struct ResNet18 {
    conv1: Conv2d,
    bn1: nn::BatchNorm,
    layers: Vec<Vec<BasicBlock>>,
}

impl ResNet18 {
    pub fn new(p: &nn::Path) -> Self {
        let mut layers = Vec::new();
        let mut cin = 64;
        for (i, (cout, stride)) in [(64, 1), (128, 2), (256, 2), (512, 2)].into_iter().enumerate() {
            let lp = p / format!("layer{}", i + 1);
            layers.push(vec![BasicBlock::new(&(&lp / 0), cin, cout, stride), BasicBlock::new(&(&lp / 1), cout, cout, 1)]);
            cin = cout;
        }
        ResNet18 { conv1: conv(p / "conv1", 3, 64, 7, 2, 3), bn1: nn::batch_norm2d(p / "bn1", 64, Default::default()), layers }
    }

    /// Stages in forward order; `conv1` is the stem (conv1, bn1, ReLU, max pooling).
    pub const STAGES: [&'static str; 5] = ["conv1", "layer1", "layer2", "layer3", "layer4"];

    /// Runs stages `from..to` (indices into [`ResNet18::STAGES`]).
    pub fn forward_stages(&self, x: &Tensor, from: usize, to: usize, train: bool) -> Tensor {
        let mut y = x.shallow_clone();
        for i in from..to {
            y = match i {
                0 => self.bn1.forward_t(&self.conv1.forward(&y), train).relu().max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false),
                1..=4 => self.layers[i - 1].iter().fold(y, |y, b| b.forward_t(&y, train)),
                _ => panic!("ResNet18 has {} stages", Self::STAGES.len()),
            };
        }
        y
    }

    pub fn featuremap(&self, x: &Tensor, train: bool) -> Tensor {
        self.forward_stages(x, 0, Self::STAGES.len(), train)
    }
}
