//! Boxes and overlaps shared by the trackers.

/// `[x, y, w, h]` → `[x1, y1, x2, y2]`.
pub fn tlwh_to_tlbr(b: [f64; 4]) -> [f64; 4] {
    [b[0], b[1], b[0] + b[2], b[1] + b[3]]
}

/// `[x1, y1, x2, y2]` → `[x, y, w, h]`.
pub fn tlbr_to_tlwh(b: [f64; 4]) -> [f64; 4] {
    [b[0], b[1], b[2] - b[0], b[3] - b[1]]
}

/// IoU of two `[x1, y1, x2, y2]` boxes. `plus_one` uses the inclusive-pixel
/// convention of `cython_bbox.bbox_overlaps` (widths are `x2 − x1 + 1`), which
/// the reference ByteTrack's association uses.
pub fn iou(a: [f64; 4], b: [f64; 4], plus_one: bool) -> f64 {
    let e = if plus_one { 1.0 } else { 0.0 };
    let iw = a[2].min(b[2]) - a[0].max(b[0]) + e;
    if iw <= 0.0 {
        return 0.0;
    }
    let ih = a[3].min(b[3]) - a[1].max(b[1]) + e;
    if ih <= 0.0 {
        return 0.0;
    }
    let area = |r: [f64; 4]| (r[2] - r[0] + e) * (r[3] - r[1] + e);
    let inter = iw * ih;
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Row-major `a.len() × b.len()` matrix of IoUs.
pub fn iou_matrix(a: &[[f64; 4]], b: &[[f64; 4]], plus_one: bool) -> Vec<f64> {
    a.iter().flat_map(|x| b.iter().map(move |y| iou(*x, *y, plus_one))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_conventions() {
        let a = [0.0, 0.0, 10.0, 10.0];
        let b = [5.0, 0.0, 15.0, 10.0];
        assert!((iou(a, b, false) - 50.0 / 150.0).abs() < 1e-12);
        assert!((iou(a, b, true) - 66.0 / 176.0).abs() < 1e-12);
        assert_eq!(iou(a, [20.0, 20.0, 30.0, 30.0], true), 0.0);
        assert_eq!(iou(a, a, false), 1.0);
    }
}
