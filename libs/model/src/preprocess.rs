//! Patches to network input: RGB, H×W (256×128), /255, ImageNet mean and std, NCHW.

use tch::{Device, Kind, Tensor};

pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Normalised NCHW planes of one packed-RGB patch.
pub fn normalise(rgb: &[u8], width: usize, height: usize) -> Vec<f32> {
    let plane = width * height;
    let mut out = vec![0.0f32; 3 * plane];
    for i in 0..plane {
        for c in 0..3 {
            out[c * plane + i] = (rgb[i * 3 + c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    out
}

/// A batch tensor `[B, 3, H, W]` of patches (each packed RGB of `width × height`).
pub fn batch(patches: &[&[u8]], width: usize, height: usize, device: Device) -> Tensor {
    let data: Vec<f32> = patches.iter().flat_map(|p| normalise(p, width, height)).collect();
    Tensor::from_slice(&data).view([patches.len() as i64, 3, height as i64, width as i64]).to_kind(Kind::Float).to_device(device)
}
