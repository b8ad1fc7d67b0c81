//! Mixed precision for training: the trainable stages computed in bf16 (the
//! CPU's bf16 dot-product units, or a GPU's), the weights kept in fp32.
//!
//! A layer computes in its input's kind: fed fp32 it is the plain fp32 layer,
//! bit for bit; fed bf16 it casts its fp32 weights to bf16 for the product
//! (the cast is differentiable, so the gradient lands on the fp32 weights, as
//! in PyTorch's autocast). BatchNorm takes bf16 input with fp32 parameters and
//! statistics as it is (libtorch's mixed-type kernel).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

rpf_proto::named_enum! {
    /// `[trainer] precision`: what the trainable stages compute in.
    pub enum Precision ("precision") {
        /// fp32 throughout.
        Fp32 = "fp32",
        /// bf16 products, fp32 weights, statistics and losses.
        Bf16 = "bf16",
        /// bf16 where the CPU has bf16 dot-product instructions (AVX-512 BF16 or AMX) or on a GPU, else fp32.
        Auto = "auto",
    }
}

impl Precision {
    /// The tensor kind the trainable stages take on `device`.
    pub fn compute_kind(self, device: tch::Device) -> Kind {
        match self {
            Precision::Fp32 => Kind::Float,
            Precision::Bf16 => Kind::BFloat16,
            Precision::Auto if device != tch::Device::Cpu || cpu_has_bf16_units() => Kind::BFloat16,
            Precision::Auto => Kind::Float,
        }
    }
}

/// Whether this CPU multiplies bf16 natively; elsewhere libtorch emulates it,
/// many times slower than fp32.
pub fn cpu_has_bf16_units() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::fs::read_to_string("/proc/cpuinfo")
            .map(|s| s.lines().find(|l| l.starts_with("flags")).is_some_and(|l| l.split_whitespace().any(|f| f == "avx512_bf16" || f == "amx_bf16")))
            .unwrap_or(false)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A 2-D convolution that computes in its input's kind.
#[derive(Debug)]
pub struct Conv2d {
    pub conv: nn::Conv2D,
    stride: i64,
    padding: i64,
    groups: i64,
}

impl Conv2d {
    #[allow(clippy::too_many_arguments)] // torchvision's Conv2d arguments, in their order
    pub fn new(p: nn::Path, cin: i64, cout: i64, k: i64, stride: i64, padding: i64, groups: i64, bias: bool) -> Conv2d {
        let conv = nn::conv2d(p, cin, cout, k, nn::ConvConfig { stride, padding, groups, bias, ..Default::default() });
        Conv2d { conv, stride, padding, groups }
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        let kind = x.kind();
        if kind == self.conv.ws.kind() {
            return self.conv.forward(x);
        }
        let bias = self.conv.bs.as_ref().map(|b| b.to_kind(kind));
        x.conv2d(&self.conv.ws.to_kind(kind), bias.as_ref(), [self.stride; 2], [self.padding; 2], [1, 1], self.groups)
    }
}

/// A linear layer applied in its input's kind.
pub fn linear(l: &nn::Linear, x: &Tensor) -> Tensor {
    let kind = x.kind();
    if kind == l.ws.kind() {
        return l.forward(x);
    }
    let bias = l.bs.as_ref().map(|b| b.to_kind(kind));
    x.linear(&l.ws.to_kind(kind), bias.as_ref())
}
