//! The resamplers written plainly, pixel by pixel, as they were first written:
//! the specification that the fast forms in [`crate::rgb`] and [`crate::patch`]
//! are tested against (equal to the bit), and their peer in `rpf bench imaging`.
//! Nothing on the frame path calls these.

use rpf_proto::BBox;

use crate::patch::RgbView;
use crate::rgb::{triangle_weights, RgbImage};

/// The resize written plainly, pixel by pixel: the specification the fast
/// [`crate::rgb::resize_bilinear`] must equal to the bit.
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

/// The square sampling written plainly: the specification of [`crate::rgb::sample_square`].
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

/// The patch resampling written plainly: the specification of [`crate::patch::crop_resize`].
pub fn crop_resize(img: RgbView<'_>, b: &BBox, w: usize, h: usize) -> Vec<u8> {
    let (iw, ih) = (img.width as i64, img.height as i64);
    let mut out = vec![0u8; w * h * 3];
    if iw == 0 || ih == 0 || img.data.len() < (iw * ih * 3) as usize {
        // No pixels to sample (the service refuses such frames before this).
        return out;
    }
    let (sx, sy) = (b.w as f64 / w as f64, b.h as f64 / h as f64);
    let px = |x: i64, y: i64, c: usize| img.data[((y.clamp(0, ih - 1) * iw + x.clamp(0, iw - 1)) * 3) as usize + c] as f64;
    for j in 0..h {
        let fy = b.y as f64 + (j as f64 + 0.5) * sy - 0.5;
        let (y0, wy) = (fy.floor() as i64, fy - fy.floor());
        for i in 0..w {
            let fx = b.x as f64 + (i as f64 + 0.5) * sx - 0.5;
            let (x0, wx) = (fx.floor() as i64, fx - fx.floor());
            for c in 0..3 {
                let top = px(x0, y0, c) * (1.0 - wx) + px(x0 + 1, y0, c) * wx;
                let bottom = px(x0, y0 + 1, c) * (1.0 - wx) + px(x0 + 1, y0 + 1, c) * wx;
                out[(j * w + i) * 3 + c] = (top * (1.0 - wy) + bottom * wy).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}
