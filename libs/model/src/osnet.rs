//! OSNet (Zhou et al. 2019), as torchreid's `osnet.py`: omni-scale residual
//! blocks of 1–4 stacked lite 3×3 convolutions fused by a shared channel gate.
//! x0_25: channels 16/64/96/128, two blocks per stage; at 256×128 input the
//! feature map after `conv5` is [B, 128, 16, 8] and the embedding 512-d.

use tch::nn::{self, ModuleT};
use tch::Tensor;

use crate::mixed_precision::{self, Conv2d};

/// conv + BatchNorm (+ ReLU): torchreid's ConvLayer / Conv1x1 / Conv1x1Linear.
#[derive(Debug)]
struct ConvBn {
    conv: Conv2d,
    bn: nn::BatchNorm,
    relu: bool,
}

impl ConvBn {
    fn new(p: &nn::Path, cin: i64, cout: i64, k: i64, stride: i64, padding: i64, relu: bool) -> Self {
        ConvBn { conv: Conv2d::new(p / "conv", cin, cout, k, stride, padding, 1, false), bn: nn::batch_norm2d(p / "bn", cout, Default::default()), relu }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let y = self.bn.forward_t(&self.conv.forward(x), train);
        if self.relu {
            y.relu()
        } else {
            y
        }
    }
}

/// 1×1 linear conv, then depth-wise 3×3, BN, ReLU.
#[derive(Debug)]
struct LightConv3x3 {
    conv1: Conv2d,
    conv2: Conv2d,
    bn: nn::BatchNorm,
}

impl LightConv3x3 {
    fn new(p: &nn::Path, cin: i64, cout: i64) -> Self {
        LightConv3x3 {
            conv1: Conv2d::new(p / "conv1", cin, cout, 1, 1, 0, 1, false),
            conv2: Conv2d::new(p / "conv2", cout, cout, 3, 1, 1, cout, false),
            bn: nn::batch_norm2d(p / "bn", cout, Default::default()),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        self.bn.forward_t(&self.conv2.forward(&self.conv1.forward(x)), train).relu()
    }
}

/// Squeeze-and-excite style gate shared by the four streams of a block.
#[derive(Debug)]
struct ChannelGate {
    fc1: Conv2d,
    fc2: Conv2d,
}

impl ChannelGate {
    fn new(p: &nn::Path, c: i64) -> Self {
        ChannelGate { fc1: Conv2d::new(p / "fc1", c, c / 16, 1, 1, 0, 1, true), fc2: Conv2d::new(p / "fc2", c / 16, c, 1, 1, 0, 1, true) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let g = x.adaptive_avg_pool2d([1, 1]);
        let g = self.fc2.forward(&self.fc1.forward(&g).relu()).sigmoid();
        x * g
    }
}

#[derive(Debug)]
struct OsBlock {
    conv1: ConvBn,
    /// Streams of 1, 2, 3 and 4 lite convs (conv2a, conv2b, conv2c, conv2d).
    streams: Vec<Vec<LightConv3x3>>,
    gate: ChannelGate,
    conv3: ConvBn,
    downsample: Option<ConvBn>,
}

impl OsBlock {
    fn new(p: &nn::Path, cin: i64, cout: i64) -> Self {
        let mid = cout / 4;
        let mut streams = vec![vec![LightConv3x3::new(&(p / "conv2a"), mid, mid)]];
        for (name, depth) in [("conv2b", 2), ("conv2c", 3), ("conv2d", 4)] {
            let sp = p / name;
            streams.push((0..depth).map(|i| LightConv3x3::new(&(&sp / i), mid, mid)).collect());
        }
        OsBlock {
            conv1: ConvBn::new(&(p / "conv1"), cin, mid, 1, 1, 0, true),
            streams,
            gate: ChannelGate::new(&(p / "gate"), mid),
            conv3: ConvBn::new(&(p / "conv3"), mid, cout, 1, 1, 0, false),
            downsample: (cin != cout).then(|| ConvBn::new(&(p / "downsample"), cin, cout, 1, 1, 0, false)),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let x1 = self.conv1.forward_t(x, train);
        let mut fused: Option<Tensor> = None;
        for stream in &self.streams {
            let mut y = x1.shallow_clone();
            for l in stream {
                y = l.forward_t(&y, train);
            }
            let g = self.gate.forward(&y);
            fused = Some(match fused {
                Some(f) => f + g,
                None => g,
            });
        }
        let x3 = self.conv3.forward_t(&fused.expect("four streams"), train);
        let identity = match &self.downsample {
            Some(d) => d.forward_t(x, train),
            None => x.shallow_clone(),
        };
        (x3 + identity).relu()
    }
}

/// A stage: blocks, then optionally a 1×1 conv and 2×2 average pooling.
#[derive(Debug)]
struct Stage {
    blocks: Vec<OsBlock>,
    transition: Option<ConvBn>,
}

impl Stage {
    fn new(p: &nn::Path, cin: i64, cout: i64, blocks: i64, reduce: bool) -> Self {
        let list = (0..blocks).map(|i| OsBlock::new(&(p / i), if i == 0 { cin } else { cout }, cout)).collect();
        let transition = reduce.then(|| ConvBn::new(&(p / blocks / 0), cout, cout, 1, 1, 0, true));
        Stage { blocks: list, transition }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let mut y = x.shallow_clone();
        for b in &self.blocks {
            y = b.forward_t(&y, train);
        }
        match &self.transition {
            Some(t) => t.forward_t(&y, train).avg_pool2d([2, 2], [2, 2], [0, 0], false, true, None::<i64>),
            None => y,
        }
    }
}

#[derive(Debug)]
pub struct OsNet {
    conv1: ConvBn,
    stages: Vec<Stage>,
    conv5: ConvBn,
    fc: nn::Linear,
    fc_bn: nn::BatchNorm,
    channels: i64,
}

impl OsNet {
    /// OSNet x0_25 under `p` (`conv1`, `conv2`…`conv5`, `fc`).
    pub fn x0_25(p: &nn::Path) -> OsNet {
        Self::new(p, [16, 64, 96, 128], [2, 2, 2], 512)
    }

    pub fn new(p: &nn::Path, ch: [i64; 4], layers: [i64; 3], feature_dim: i64) -> OsNet {
        OsNet {
            conv1: ConvBn::new(&(p / "conv1"), 3, ch[0], 7, 2, 3, true),
            stages: vec![
                Stage::new(&(p / "conv2"), ch[0], ch[1], layers[0], true),
                Stage::new(&(p / "conv3"), ch[1], ch[2], layers[1], true),
                Stage::new(&(p / "conv4"), ch[2], ch[3], layers[2], false),
            ],
            conv5: ConvBn::new(&(p / "conv5"), ch[3], ch[3], 1, 1, 0, true),
            fc: nn::linear(p / "fc" / 0, ch[3], feature_dim, Default::default()),
            fc_bn: nn::batch_norm1d(p / "fc" / 1, feature_dim, Default::default()),
            channels: ch[3],
        }
    }

    pub fn channels(&self) -> i64 {
        self.channels
    }

    /// Stages in forward order; the feature map is the output of the last.
    pub const STAGES: [&'static str; 5] = ["conv1", "conv2", "conv3", "conv4", "conv5"];

    /// Runs stages `from..to` (indices into [`OsNet::STAGES`]); `conv1` includes the max pooling.
    pub fn forward_stages(&self, x: &Tensor, from: usize, to: usize, train: bool) -> Tensor {
        let mut y = x.shallow_clone();
        for i in from..to {
            y = match i {
                0 => self.conv1.forward_t(&y, train).max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false),
                1..=3 => self.stages[i - 1].forward_t(&y, train),
                4 => self.conv5.forward_t(&y, train),
                _ => panic!("OSNet has {} stages", Self::STAGES.len()),
            };
        }
        y
    }

    pub fn featuremap(&self, x: &Tensor, train: bool) -> Tensor {
        self.forward_stages(x, 0, Self::STAGES.len(), train)
    }

    /// Every (conv, BatchNorm) pair of the feature-map network, as variable-name
    /// prefixes, in torchreid's forward order — the order an ONNX export of it
    /// lists its BatchNorm-folded convolutions in.
    pub fn folded_layers(&self) -> Vec<(String, String)> {
        let pair = |p: String, conv: &str| (format!("{p}.{conv}"), format!("{p}.bn"));
        let mut out = vec![pair("conv1".into(), "conv")];
        for (si, stage) in self.stages.iter().enumerate() {
            let name = Self::STAGES[si + 1];
            for (bi, block) in stage.blocks.iter().enumerate() {
                let p = format!("{name}.{bi}");
                out.push(pair(format!("{p}.conv1"), "conv"));
                out.push(pair(format!("{p}.conv2a"), "conv2"));
                for (stream, depth) in [("conv2b", 2), ("conv2c", 3), ("conv2d", 4)] {
                    for j in 0..depth {
                        out.push(pair(format!("{p}.{stream}.{j}"), "conv2"));
                    }
                }
                out.push(pair(format!("{p}.conv3"), "conv"));
                if block.downsample.is_some() {
                    out.push(pair(format!("{p}.downsample"), "conv"));
                }
            }
            if stage.transition.is_some() {
                out.push(pair(format!("{name}.{}.0", stage.blocks.len()), "conv"));
            }
        }
        out.push(pair("conv5".into(), "conv"));
        out
    }

    pub fn global(&self, fmap: &Tensor, train: bool) -> Tensor {
        let v = fmap.adaptive_avg_pool2d([1, 1]).flatten(1, -1);
        self.fc_bn.forward_t(&mixed_precision::linear(&self.fc, &v), train).relu()
    }
}
