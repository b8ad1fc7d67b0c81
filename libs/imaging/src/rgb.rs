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
pub(crate) fn triangle_weights(src: usize, dst: usize) -> Vec<(usize, Vec<f32>)> {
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
///
/// Each output value is the same f32 sum, term by term in the same order, as
/// the plain per-pixel loop ([`crate::reference::resize_bilinear`]), so results are equal to
/// the bit; the loops are only arranged so that the vertical pass runs along
/// whole rows and the horizontal one reads each source pixel's three channels
/// together (11 ms → about 1 ms for a 768×576 frame into YOLOX's 416×312).
pub fn resize_bilinear(img: &RgbImage, dw: usize, dh: usize) -> RgbImage {
    let (sw, sh) = (img.width as usize, img.height as usize);
    let xw = triangle_weights(sw, dw);
    let yw = triangle_weights(sh, dh);
    let round = round_to_u8;
    // The horizontal taps, padded with zero weights to one length: adding 0 × a
    // pixel to a sum that is ≥ +0 leaves it unchanged, to the bit.
    let taps = xw.iter().map(|(_, w)| w.len()).max().unwrap_or(0);
    let lo_x: Vec<usize> = xw.iter().map(|(lo, _)| *lo).collect();
    let w_x: Vec<f32> = xw.iter().flat_map(|(_, w)| w.iter().copied().chain(std::iter::repeat(0.0)).take(taps)).collect();
    let mut row = vec![0.0f32; (sw + taps) * 3];
    let mut mid = vec![0u8; dw * sh * 3];
    for (src_row, mid_row) in img.data.chunks_exact(sw * 3).zip(mid.chunks_exact_mut(dw * 3)) {
        row.iter_mut().zip(src_row).for_each(|(f, b)| *f = *b as f32);
        for ((lo, w), out) in lo_x.iter().zip(w_x.chunks_exact(taps.max(1))).zip(mid_row.chunks_exact_mut(3)) {
            let px = &row[lo * 3..(lo + taps) * 3];
            let mut acc = [0.0f32; 3];
            for (wk, px) in w.iter().zip(px.chunks_exact(3)) {
                acc[0] += wk * px[0];
                acc[1] += wk * px[1];
                acc[2] += wk * px[2];
            }
            out[0] = round(acc[0]);
            out[1] = round(acc[1]);
            out[2] = round(acc[2]);
        }
    }
    let row_len = dw * 3;
    let mut out = vec![0u8; row_len * dh];
    let mut acc = vec![0.0f32; row_len];
    for ((lo, w), out_row) in yw.iter().zip(out.chunks_exact_mut(row_len)) {
        acc.iter_mut().for_each(|a| *a = 0.0);
        for (k, wk) in w.iter().enumerate() {
            let mid_row = &mid[(lo + k) * row_len..(lo + k + 1) * row_len];
            acc.iter_mut().zip(mid_row).for_each(|(a, m)| *a += wk * *m as f32);
        }
        out_row.iter_mut().zip(&acc).for_each(|(o, a)| *o = round(*a));
    }
    RgbImage { width: dw as u32, height: dh as u32, data: out }
}

/// `v.round().clamp(0.0, 255.0) as u8`, to the bit, without `f32::round`: on
/// the x86-64 baseline (no SSE4.1) that is a libm call, a million of them per
/// frame. Clamping first changes nothing (a negative rounds to ≤ 0, above 255 to
/// ≥ 255); on [0, 255] the truncation and the fraction are exact.
#[inline]
fn round_to_u8(v: f32) -> u8 {
    let v = v.clamp(0.0, 255.0);
    let whole = v as u32;
    (whole + u32::from(v - whole as f32 >= 0.5)) as u8
}

/// Samples the square `[x0, x0+side) × [y0, y0+side)` of `img` into `n × n`
/// (bilinear; outside the image is black) and hands each pixel to `put`.
///
/// The same arithmetic as the plain per-pixel form ([`crate::reference::sample_square`]),
/// to the bit: each column's and row's source index and weight are computed once,
/// and a pixel whose four neighbours lie inside the image reads them directly.
pub fn sample_square(img: &RgbImage, x0: f64, y0: f64, side: f64, n: usize, mut put: impl FnMut(usize, usize, [f32; 3])) {
    let (w, h) = (img.width as i64, img.height as i64);
    let scale = side / n as f64;
    let at = |start: f64, k: usize| {
        let s = start + (k as f64 + 0.5) * scale - 0.5;
        let f = s.floor();
        (f as i64, (s - f) as f32)
    };
    let cols: Vec<(i64, f32)> = (0..n).map(|i| at(x0, i)).collect();
    let get = |x: i64, y: i64, c: usize| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            img.data[((y * w + x) * 3) as usize + c] as f32
        }
    };
    let stride = (w * 3) as usize;
    for j in 0..n {
        let (iy, wy) = at(y0, j);
        let row_inside = iy >= 0 && iy + 1 < h;
        for (i, &(ix, wx)) in cols.iter().enumerate() {
            let mut out = [0.0f32; 3];
            if row_inside && ix >= 0 && ix + 1 < w {
                let k = iy as usize * stride + ix as usize * 3;
                let (p00, p10) = (&img.data[k..k + 3], &img.data[k + 3..k + 6]);
                let (p01, p11) = (&img.data[k + stride..k + stride + 3], &img.data[k + stride + 3..k + stride + 6]);
                for (c, o) in out.iter_mut().enumerate() {
                    let top = p00[c] as f32 * (1.0 - wx) + p10[c] as f32 * wx;
                    let bottom = p01[c] as f32 * (1.0 - wx) + p11[c] as f32 * wx;
                    *o = top * (1.0 - wy) + bottom * wy;
                }
            } else {
                for (c, o) in out.iter_mut().enumerate() {
                    let top = get(ix, iy, c) * (1.0 - wx) + get(ix + 1, iy, c) * wx;
                    let bottom = get(ix, iy + 1, c) * (1.0 - wx) + get(ix + 1, iy + 1, c) * wx;
                    *o = top * (1.0 - wy) + bottom * wy;
                }
            }
            put(i, j, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_square_sampling_equals_the_plain_one_to_the_bit() {
        let img = pattern(768, 576);
        // Inside the image, across each edge and corner, larger than the image, upscaled and downscaled.
        for (x0, y0, side, n) in
            [(300.0, 100.0, 160.0, 256), (-40.5, 500.25, 130.0, 256), (700.0, -20.0, 90.0, 64), (-100.0, -100.0, 1000.0, 128), (10.3, 20.7, 3.0, 16)]
        {
            let (mut fast, mut plain) = (Vec::new(), Vec::new());
            sample_square(&img, x0, y0, side, n, |i, j, v| fast.push((i, j, v.map(f32::to_bits))));
            crate::reference::sample_square(&img, x0, y0, side, n, |i, j, v| plain.push((i, j, v.map(f32::to_bits))));
            assert!(fast == plain, "square at ({x0}, {y0}), side {side}, {n}×{n}");
        }
    }

    /// A deterministic, textured test image (every value 0–255 occurs).
    fn pattern(w: u32, h: u32) -> RgbImage {
        let data = (0..w * h * 3).map(|i| ((i.wrapping_mul(2_654_435_761) >> 7) ^ (i / 3)) as u8).collect();
        RgbImage { width: w, height: h, data }
    }

    #[test]
    fn the_fast_resize_equals_the_plain_one_to_the_bit() {
        // YOLOX's letterbox sizes for PETS09 and the demo, an upscale, and odd sizes.
        for (sw, sh, dw, dh) in [(768, 576, 416, 312), (640, 360, 416, 234), (37, 91, 128, 256), (101, 53, 17, 9), (5, 5, 5, 5)] {
            let img = pattern(sw, sh);
            assert_eq!(resize_bilinear(&img, dw, dh), crate::reference::resize_bilinear(&img, dw, dh), "{sw}×{sh} → {dw}×{dh}");
        }
    }

    #[test]
    fn rounding_to_a_byte_is_rounding_and_clamping() {
        let same = |v: f32| assert_eq!(round_to_u8(v), v.round().clamp(0.0, 255.0) as u8, "{v}");
        // Every step of 1/1024 over the range and past both ends, and the few floats on
        // either side of each integer and each half, where rounding decides.
        (-3 * 1024..260 * 1024).for_each(|i| same(i as f32 / 1024.0));
        for n in -3..=260 {
            for base in [n as f32, n as f32 + 0.5] {
                let (mut up, mut down) = (base, base);
                for _ in 0..4 {
                    same(up);
                    same(down);
                    up = up.next_up();
                    down = down.next_down();
                }
            }
        }
        [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MIN_POSITIVE, -0.0].into_iter().for_each(same);
    }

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
