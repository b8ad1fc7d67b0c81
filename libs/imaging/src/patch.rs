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

#[cfg(test)]
mod tests {
    use super::*;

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
