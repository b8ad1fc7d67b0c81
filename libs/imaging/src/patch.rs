//! Person patches: a track's box cut from the frame and resampled (bilinear)
//! to the extractor's input size, packed RGB.

use rpf_proto::BBox;

/// A borrowed packed-RGB frame.
#[derive(Debug, Clone, Copy)]
pub struct RgbView<'a> {
    pub width: u32,
    pub height: u32,
    pub data: &'a [u8],
}

/// The box resampled to `w × h` (outside the frame: edge pixels repeat).
///
/// The same f64 arithmetic as the plain per-pixel form ([`crate::reference::crop_resize`]),
/// to the bit: each column's source index and weight are computed once, pixels whose
/// four neighbours lie in the frame are read directly, and the rounding avoids
/// `f64::round` (a libm call on the x86-64 baseline, 98 304 of them per patch).
pub fn crop_resize(img: RgbView<'_>, b: &BBox, w: usize, h: usize) -> Vec<u8> {
    let (iw, ih) = (img.width as i64, img.height as i64);
    let mut out = vec![0u8; w * h * 3];
    if iw == 0 || ih == 0 || img.data.len() < (iw * ih * 3) as usize {
        // No pixels to sample (the service refuses such frames before this).
        return out;
    }
    let (sx, sy) = (b.w as f64 / w as f64, b.h as f64 / h as f64);
    let px = |x: i64, y: i64, c: usize| img.data[((y.clamp(0, ih - 1) * iw + x.clamp(0, iw - 1)) * 3) as usize + c] as f64;
    let cols: Vec<(i64, f64)> = (0..w)
        .map(|i| {
            let fx = b.x as f64 + (i as f64 + 0.5) * sx - 0.5;
            (fx.floor() as i64, fx - fx.floor())
        })
        .collect();
    let stride = (iw * 3) as usize;
    for (j, out_row) in out.chunks_exact_mut(w * 3).enumerate() {
        let fy = b.y as f64 + (j as f64 + 0.5) * sy - 0.5;
        let (y0, wy) = (fy.floor() as i64, fy - fy.floor());
        let row_inside = y0 >= 0 && y0 + 1 < ih;
        for (&(x0, wx), o) in cols.iter().zip(out_row.chunks_exact_mut(3)) {
            if row_inside && x0 >= 0 && x0 + 1 < iw {
                let k = y0 as usize * stride + x0 as usize * 3;
                let (p00, p10) = (&img.data[k..k + 3], &img.data[k + 3..k + 6]);
                let (p01, p11) = (&img.data[k + stride..k + stride + 3], &img.data[k + stride + 3..k + stride + 6]);
                for c in 0..3 {
                    let top = p00[c] as f64 * (1.0 - wx) + p10[c] as f64 * wx;
                    let bottom = p01[c] as f64 * (1.0 - wx) + p11[c] as f64 * wx;
                    o[c] = round_to_u8(top * (1.0 - wy) + bottom * wy);
                }
            } else {
                for c in 0..3 {
                    let top = px(x0, y0, c) * (1.0 - wx) + px(x0 + 1, y0, c) * wx;
                    let bottom = px(x0, y0 + 1, c) * (1.0 - wx) + px(x0 + 1, y0 + 1, c) * wx;
                    o[c] = round_to_u8(top * (1.0 - wy) + bottom * wy);
                }
            }
        }
    }
    out
}

/// `v.round().clamp(0.0, 255.0) as u8`, to the bit (see `crate::rgb`'s f32 twin):
/// clamping first changes nothing, and on [0, 255] truncation and fraction are exact.
#[inline]
fn round_to_u8(v: f64) -> u8 {
    let v = v.clamp(0.0, 255.0);
    let whole = v as u32;
    (whole + u32::from(v - whole as f64 >= 0.5)) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_patch_equals_the_plain_one_to_the_bit() {
        let (iw, ih) = (768u32, 576u32);
        let data: Vec<u8> = (0..iw * ih * 3).map(|i| ((i.wrapping_mul(2_654_435_761) >> 7) ^ (i / 3)) as u8).collect();
        let img = RgbView { width: iw, height: ih, data: &data };
        // Inside, across each edge and corner, larger than the frame, fractional boxes.
        for b in [(300.2, 100.7, 60.3, 170.9), (-20.0, 500.0, 50.0, 120.0), (740.5, -30.5, 45.0, 100.0), (-50.0, -50.0, 900.0, 700.0), (10.0, 10.0, 1.5, 2.5)] {
            let b = BBox { x: b.0, y: b.1, w: b.2, h: b.3 };
            assert_eq!(crop_resize(img, &b, 128, 256), crate::reference::crop_resize(img, &b, 128, 256), "{b:?}");
        }
        for v in [-1.0f64, 0.49999999999999994, 0.5, 1.5, 2.5, 254.5, 254.49999999999997, 255.5, 300.0, f64::NAN] {
            assert_eq!(round_to_u8(v), v.round().clamp(0.0, 255.0) as u8, "{v}");
        }
    }

    #[test]
    fn a_box_of_the_target_size_is_copied() {
        let data: Vec<u8> = (0..4 * 4 * 3).map(|v| v as u8).collect();
        let img = RgbView { width: 4, height: 4, data: &data };
        let p = crop_resize(img, &BBox { x: 1.0, y: 1.0, w: 2.0, h: 2.0 }, 2, 2);
        let want: Vec<u8> = [(1, 1), (2, 1), (1, 2), (2, 2)].iter().flat_map(|(x, y)| (0..3).map(move |c| ((y * 4 + x) * 3 + c) as u8)).collect();
        assert_eq!(p, want);
    }

    #[test]
    fn a_frame_without_pixels_gives_a_black_patch_not_a_panic() {
        let img = RgbView { width: 0, height: 0, data: &[] };
        assert_eq!(crop_resize(img, &BBox { x: 0.0, y: 0.0, w: 10.0, h: 20.0 }, 4, 8), vec![0; 4 * 8 * 3]);
    }
}
