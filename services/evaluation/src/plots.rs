//! Pictures of a run, drawn straight into PNGs (no fonts: the colours are
//! documented here and in the README).
//!
//! `confidence.png` (one column per frame, left to right):
//! - top band: lifecycle state — grey initial, yellow initial-training,
//!   green tracking, orange re-identifying, blue locked (`--reid none`);
//! - second band: ground truth — dark when the target is present;
//! - third band: outcome — green success, red wrong target, white nothing output;
//! - plot: target confidence 0…1 (black), δ_sw and δ_reid as grey lines.
//!
//! `success.png`: one bar pair per task, success (green) and wrong-target rate
//! (red), 0…1 with grid lines every 0.1; a thin black line marks 0.9.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::following_metrics::{is_success, FrameRecord};

const GREY: Rgb<u8> = Rgb([170, 170, 170]);
const LIGHT: Rgb<u8> = Rgb([225, 225, 225]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GREEN: Rgb<u8> = Rgb([40, 160, 60]);
const RED: Rgb<u8> = Rgb([210, 40, 40]);

pub(crate) fn state_colour(state: &str) -> Rgb<u8> {
    match state {
        "initial-training" => Rgb([230, 200, 40]),
        "tracking" => GREEN,
        "re-identifying" => Rgb([240, 140, 30]),
        "locked" => Rgb([60, 110, 220]),
        _ => GREY,
    }
}

fn fill(img: &mut RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, c: Rgb<u8>) {
    for y in y0..y1.min(img.height()) {
        for x in x0..x1.min(img.width()) {
            img.put_pixel(x, y, c);
        }
    }
}

/// The confidence timeline of one run.
pub fn confidence_timeline(records: &[FrameRecord], thresholds: &[f32], path: &Path) -> Result<(), image::ImageError> {
    let col = (1200 / records.len().max(1)).clamp(1, 4) as u32;
    let width = (records.len() as u32 * col).max(1);
    let (band, plot) = (14u32, 200u32);
    let height = 3 * band + 6 + plot;
    let mut img = RgbImage::from_pixel(width, height, WHITE);
    let top = 3 * band + 6;
    for t in thresholds {
        let y = top + ((1.0 - t.clamp(0.0, 1.0)) * (plot - 1) as f32) as u32;
        fill(&mut img, 0, y, width, y + 1, LIGHT);
    }
    let mut last_y: Option<u32> = None;
    for (i, r) in records.iter().enumerate() {
        let x = i as u32 * col;
        fill(&mut img, x, 0, x + col, band, state_colour(&r.state));
        fill(&mut img, x, band, x + col, 2 * band, if r.gt.is_some() { Rgb([50, 50, 50]) } else { LIGHT });
        let outcome = match (&r.output, is_success(r.output.as_ref(), r.gt.as_ref())) {
            (_, true) => GREEN,
            (Some(_), false) => RED,
            (None, _) => WHITE,
        };
        fill(&mut img, x, 2 * band, x + col, 3 * band, outcome);
        let y = top + ((1.0 - r.confidence.clamp(0.0, 1.0)) * (plot - 1) as f32) as u32;
        let (a, b) = match last_y {
            Some(l) => (l.min(y), l.max(y) + 1),
            None => (y, y + 1),
        };
        fill(&mut img, x, a, x + col, b, BLACK);
        last_y = Some(y);
    }
    img.save(path)
}

/// Success and wrong-target rate per task.
pub fn success_bars(rows: &[(String, f64, f64)], path: &Path) -> Result<(), image::ImageError> {
    let (bar, gap, height) = (14u32, 10u32, 300u32);
    let width = rows.len() as u32 * (2 * bar + gap) + gap;
    let mut img = RgbImage::from_pixel(width.max(1), height, WHITE);
    for k in 1..10 {
        let y = height - (k * height / 10);
        fill(&mut img, 0, y, width, y + 1, LIGHT);
    }
    for (i, (_, success, wrong)) in rows.iter().enumerate() {
        let x = gap + i as u32 * (2 * bar + gap);
        let hs = (success.clamp(0.0, 1.0) * height as f64) as u32;
        let hw = (wrong.clamp(0.0, 1.0) * height as f64) as u32;
        fill(&mut img, x, height - hs, x + bar, height, GREEN);
        fill(&mut img, x + bar, height - hw, x + 2 * bar, height, RED);
    }
    let y = height - 9 * height / 10;
    fill(&mut img, 0, y, width, y + 1, BLACK);
    img.save(path)
}

/// Colours of the methods of an OCL plot, in the order given.
pub const CURVE_COLOURS: [Rgb<u8>; 5] = [GREEN, RED, GREY, Rgb([60, 110, 220]), Rgb([240, 140, 30])];

/// `ocl.png`: mean accuracy on the segments seen so far against segments
/// learned (the paper's Fig. 3), one line per method in [`CURVE_COLOURS`]
/// order; y from 0.5 (bottom) to 1.0 (top), grid lines every 0.05.
pub fn ocl_curves(curves: &[Vec<f64>], path: &Path) -> Result<(), image::ImageError> {
    let (w, h, step) = (480u32, 240u32, 60u32);
    let mut img = RgbImage::from_pixel(w, h, WHITE);
    for k in 1..10 {
        let y = h - k * h / 10;
        fill(&mut img, 0, y, w, y + 1, LIGHT);
    }
    let y_of = |a: f64| (((1.0 - a.clamp(0.5, 1.0)) / 0.5) * (h - 1) as f64) as i64;
    for (c, curve) in curves.iter().enumerate() {
        let colour = CURVE_COLOURS[c % CURVE_COLOURS.len()];
        for (i, a) in curve.iter().enumerate() {
            let x = 20 + i as u32 * step;
            let y = y_of(*a) as u32;
            fill(&mut img, x.saturating_sub(3), y.saturating_sub(3), x + 4, y + 4, colour);
            if let Some(next) = curve.get(i + 1) {
                let (y0, y1) = (y_of(*a), y_of(*next));
                for dx in 0..step {
                    let yy = y0 + (y1 - y0) * dx as i64 / step as i64;
                    fill(&mut img, x + dx, yy as u32, x + dx + 1, yy as u32 + 2, colour);
                }
            }
        }
    }
    img.save(path)
}
