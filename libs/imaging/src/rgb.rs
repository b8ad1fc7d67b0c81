//! Image helpers: packed RGB buffers, decoding frames, OpenCV-compatible bilinear sampling.

use rpf_proto::Frame;

/// A packed 8-bit RGB image.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl RgbImage {
    pub fn from_frame(frame: &Frame) -> Result<RgbImage, crate::encoding::PixelError> {
        Ok(RgbImage { width: frame.width, height: frame.height, data: crate::encoding::frame_rgb(frame)? })
    }

    /// An image file (any format `image` reads), as packed RGB.
    pub fn open(path: &std::path::Path) -> Result<RgbImage, image::ImageError> {
        let img = image::open(path)?.into_rgb8();
        Ok(RgbImage { width: img.width(), height: img.height(), data: img.into_raw() })
    }
}

/// Per output index: first source index and normalised weights of PIL's
/// bilinear (triangle) filter, whose support widens with the downscale factor
/// (so downscaling averages, i.e. antialiases, as `PIL.Image.resize(…, BILINEAR)`).
fn triangle_weights(src: usize, dst: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = src as f64 / dst as f64;
    let support = scale.max(1.0);
    let ss = 1.0 / scale.max(1.0);
    (0..dst)
        .map(|d| {
            let center = (d as f64 + 0.5) * scale;
            let lo = ((center - support + 0.5) as i64).max(0) as usize;
            let hi = ((center + support + 0.5) as i64).min(src as i64) as usize;
            let mut w: Vec<f64> = (lo..hi).map(|x| (1.0 - ((x as f64 - center + 0.5) * ss).abs()).max(0.0)).collect();
            let total: f64 = w.iter().sum();
            if total > 0.0 {
                w.iter_mut().for_each(|v| *v /= total);
            }
            (lo, w.into_iter().map(|v| v as f32).collect())
        })
        .collect()
}

/// Resizes `img` to `dw × dh` as PIL's bilinear filter does: horizontal pass,
/// then vertical, each rounded to 8 bits.
pub fn resize_bilinear(img: &RgbImage, dw: usize, dh: usize) -> RgbImage {
    let (sw, sh) = (img.width as usize, img.height as usize);
    let xw = triangle_weights(sw, dw);
    let yw = triangle_weights(sh, dh);
    let round = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    let mut mid = vec![0u8; dw * sh * 3];
    for y in 0..sh {
        let row = &img.data[y * sw * 3..(y + 1) * sw * 3];
        for (x, (lo, w)) in xw.iter().enumerate() {
            for c in 0..3 {
                let v: f32 = w.iter().enumerate().map(|(k, wk)| wk * row[(lo + k) * 3 + c] as f32).sum();
                mid[(y * dw + x) * 3 + c] = round(v);
            }
        }
    }
    let mut out = vec![0u8; dw * dh * 3];
    for (y, (lo, w)) in yw.iter().enumerate() {
        for x in 0..dw {
            for c in 0..3 {
                let v: f32 = w.iter().enumerate().map(|(k, wk)| wk * mid[((lo + k) * dw + x) * 3 + c] as f32).sum();
                out[(y * dw + x) * 3 + c] = round(v);
            }
        }
    }
    RgbImage { width: dw as u32, height: dh as u32, data: out }
}

/// Samples the square `[x0, x0+side) × [y0, y0+side)` of `img` into `n × n`
/// (bilinear; outside the image is black) and hands each pixel to `put`.
pub fn sample_square(img: &RgbImage, x0: f64, y0: f64, side: f64, n: usize, mut put: impl FnMut(usize, usize, [f32; 3])) {
    let (w, h) = (img.width as i64, img.height as i64);
    let scale = side / n as f64;
    let get = |x: i64, y: i64, c: usize| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            img.data[((y * w + x) * 3) as usize + c] as f32
        }
    };
    for j in 0..n {
        let sy = y0 + (j as f64 + 0.5) * scale - 0.5;
        let (fy, wy) = (sy.floor(), (sy - sy.floor()) as f32);
        for i in 0..n {
            let sx = x0 + (i as f64 + 0.5) * scale - 0.5;
            let (fx, wx) = (sx.floor(), (sx - sx.floor()) as f32);
            let (ix, iy) = (fx as i64, fy as i64);
            let mut out = [0.0f32; 3];
            for (c, o) in out.iter_mut().enumerate() {
                let top = get(ix, iy, c) * (1.0 - wx) + get(ix + 1, iy, c) * wx;
                let bottom = get(ix, iy + 1, c) * (1.0 - wx) + get(ix + 1, iy + 1, c) * wx;
                *o = top * (1.0 - wy) + bottom * wy;
            }
            put(i, j, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscaling_by_two_averages_pixel_pairs() {
        // One row 0, 100, 200, 50 → PIL bilinear to width 2: triangle over 4 taps each.
        let img = RgbImage { width: 4, height: 1, data: [0u8, 100, 200, 50].iter().flat_map(|v| [*v; 3]).collect() };
        let out = resize_bilinear(&img, 2, 1);
        // Weights for output 0: x=0 (0.75→norm), x=1, x=2 ; computed by hand: (0.75·0 + 0.75·100 + 0.25·200) / 1.75.
        assert_eq!(out.data[0], ((0.75 * 100.0 + 0.25 * 200.0) / 1.75f32).round() as u8);
        let same = resize_bilinear(&img, 4, 1);
        assert_eq!(same.data, img.data);
    }
}
