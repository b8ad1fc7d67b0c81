//! Pictures of a run, drawn with `plotters` (axes, tick labels, units and a
//! legend on every plot; text in DejaVu Sans from the `dejavu` crate, so no
//! system font is needed), saved as PNG by `image`.
//!
//! - `confidence.png`: the target's confidence per frame with δ_sw and δ_reid,
//!   over three bands (lifecycle state; ground truth: target present, absent
//!   or not scored; outcome: success, wrong target, nothing output);
//! - `success_<method>.png`: success and wrong-target rate per task, task ids
//!   on the x axis, the 0.9 goal as a line;
//! - `ocl.png`: mean accuracy on the segments seen so far against segments
//!   learned (the paper's Fig. 3), one line per method.

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::{IntoSegmentedCoord, SegmentValue};
use plotters::prelude::*;

use crate::following_metrics::{is_success, FrameRecord};
use crate::frame_state::FrameState;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("drawing {path}")]
    Draw {
        path: String,
        #[source]
        source: DrawError,
    },
    #[error("writing {path}")]
    Save {
        path: String,
        #[source]
        source: image::ImageError,
    },
}

const GREY: RGBColor = RGBColor(170, 170, 170);
const LIGHT: RGBColor = RGBColor(225, 225, 225);
const DARK: RGBColor = RGBColor(50, 50, 50);
const GREEN_: RGBColor = RGBColor(40, 160, 60);
const RED_: RGBColor = RGBColor(210, 40, 40);
const YELLOW_: RGBColor = RGBColor(230, 200, 40);
const ORANGE: RGBColor = RGBColor(240, 140, 30);
const BLUE_: RGBColor = RGBColor(60, 110, 220);

/// The lifecycle states and their colour (also the annotated video's).
/// (No output is drawn like "initial": nothing was said.)
pub const STATE_COLOURS: [(FrameState, RGBColor); 5] = [
    (FrameState::Initial, GREY),
    (FrameState::InitialTraining, YELLOW_),
    (FrameState::Tracking, GREEN_),
    (FrameState::Reidentifying, ORANGE),
    (FrameState::Locked, BLUE_),
];

pub(crate) fn state_colour(state: FrameState) -> image::Rgb<u8> {
    let c = state_rgb(state);
    image::Rgb([c.0, c.1, c.2])
}

fn state_rgb(state: FrameState) -> RGBColor {
    STATE_COLOURS.iter().find(|(s, _)| *s == state).map(|(_, c)| *c).unwrap_or(GREY)
}

/// Colours of the methods of an OCL plot, in the order given.
pub const CURVE_COLOURS: [RGBColor; 5] = [GREEN_, RED_, GREY, BLUE_, ORANGE];

fn register_font() {
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans is a valid font"));
    });
}

/// What plotters reports (its error types are generic over the backend).
pub type DrawError = Box<dyn std::error::Error + Send + Sync>;

/// Draws into a white RGB canvas of `size` and saves it as PNG.
fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), DrawError>,
) -> Result<(), PlotError> {
    register_font();
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw(root.clone()).map_err(|source| PlotError::Draw { path: path.display().to_string(), source })?;
        root.present().map_err(|e| PlotError::Draw { path: path.display().to_string(), source: e.into() })?;
    }
    let img = image::RgbImage::from_raw(size.0, size.1, buf).expect("buffer of the canvas size");
    img.save(path).map_err(|source| PlotError::Save { path: path.display().to_string(), source })
}

/// The chart's series names in a framed box at `position`.
fn series_legend<'a, X: Ranged, Y: Ranged>(
    c: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    position: SeriesLabelPosition,
) -> Result<(), DrawError> {
    c.configure_series_labels().position(position).background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(("sans-serif", 13)).draw()?;
    Ok(())
}

/// A row of coloured boxes with their names, left to right from `x`.
fn legend_row<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>, y: i32, title: &str, items: &[(&str, RGBColor)]) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let font = ("sans-serif", 13).into_font();
    area.draw(&Text::new(title.to_string(), (10, y), font.clone()))?;
    let mut x = 130;
    for (name, c) in items {
        area.draw(&Rectangle::new([(x, y + 1), (x + 14, y + 13)], c.filled()))?;
        area.draw(&Rectangle::new([(x, y + 1), (x + 14, y + 13)], BLACK.stroke_width(1)))?;
        area.draw(&Text::new(name.to_string(), (x + 19, y), font.clone()))?;
        x += 19 + 8 * name.len() as i32 + 22;
    }
    Ok(())
}

/// The confidence timeline of one run: `thresholds` are (name, value) lines, e.g. ("δ_sw", 0.5).
pub fn confidence_timeline(records: &[FrameRecord], thresholds: &[(&str, f32)], title: &str, path: &Path) -> Result<(), PlotError> {
    // The frames the run scored (a PETS09 task starts where its target first appears).
    let first = records.first().map(|r| r.frame).unwrap_or(0);
    let n = records.last().map(|r| r.frame + 1).unwrap_or(1).max(first + 1);
    draw_png(path, (1200, 560), |root| {
        root.fill(&WHITE)?;
        let (charts, legend) = root.split_vertically(505);
        let (bands, plot) = charts.split_vertically(150);
        let mut b = ChartBuilder::on(&bands)
            .caption(title, ("sans-serif", 18))
            .margin_left(10)
            .margin_right(20)
            .y_label_area_size(110)
            .build_cartesian_2d(first..n, (0u32..2).into_segmented())?;
        b.configure_mesh()
            .disable_x_mesh()
            .disable_y_mesh()
            // (x_labels(0) makes plotters 0.3.7 loop forever in compute_u64_key_points.)
            .x_labels(10)
            .x_label_formatter(&|_| String::new())
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(2) => "state".into(),
                SegmentValue::CenterOf(1) => "ground truth".into(),
                SegmentValue::CenterOf(0) => "outcome".into(),
                _ => String::new(),
            })
            .draw()?;
        let row = |k: u32| (SegmentValue::Exact(k), SegmentValue::Exact(k + 1));
        b.draw_series(records.iter().flat_map(|r| {
            let (x0, x1) = (r.frame, r.frame + 1);
            let gt = if r.ignored {
                LIGHT
            } else if r.gt.is_some() {
                DARK
            } else {
                WHITE
            };
            let outcome = match (&r.output, is_success(r.output.as_ref(), r.gt.as_ref())) {
                _ if r.ignored => LIGHT,
                (_, true) => GREEN_,
                (Some(_), false) => RED_,
                (None, _) => WHITE,
            };
            [(2, state_rgb(r.state)), (1, gt), (0, outcome)].map(move |(k, c)| {
                let (lo, hi) = row(k);
                Rectangle::new([(x0, hi), (x1, lo)], c.filled())
            })
        }))?;

        let mut c = ChartBuilder::on(&plot)
            .margin_left(10)
            .margin_right(20)
            .margin_top(6)
            .x_label_area_size(40)
            .y_label_area_size(110)
            .build_cartesian_2d(first..n, 0f64..1f64)?;
        c.configure_mesh().x_desc("frame").y_desc("target confidence").light_line_style(LIGHT.mix(0.6)).draw()?;
        for (i, (name, t)) in thresholds.iter().enumerate() {
            let colour = if i == 0 { BLUE_ } else { ORANGE };
            let t = *t as f64;
            c.draw_series(DashedLineSeries::new([(first, t), (n, t)], 8, 5, colour.stroke_width(2)))?
                .label(format!("{name} = {t:.2}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        c.draw_series(LineSeries::new(records.iter().map(|r| (r.frame, r.confidence.clamp(0.0, 1.0) as f64)), BLACK.stroke_width(1)))?
            .label("target confidence")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        series_legend(&mut c, SeriesLabelPosition::LowerRight)?;

        let states: Vec<(&str, RGBColor)> = STATE_COLOURS.iter().map(|(s, c)| (s.name(), *c)).collect();
        legend_row(&legend, 4, "state", &states)?;
        legend_row(
            &legend,
            24,
            "truth / outcome",
            &[("target present", DARK), ("not scored", LIGHT), ("success", GREEN_), ("wrong target", RED_), ("no output", WHITE)],
        )?;
        Ok(())
    })
}

/// Success and wrong-target rate per task: rows of (task id, success, wrong-target rate).
pub fn success_bars(rows: &[(String, f64, f64)], title: &str, path: &Path) -> Result<(), PlotError> {
    let n = rows.len().max(1);
    let width = (160 + 46 * n as u32).max(480);
    draw_png(path, (width, 380), |root| {
        root.fill(&WHITE)?;
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((0u32..n as u32 - 1).into_segmented(), 0f64..1.3f64)?;
        let ids: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        c.configure_mesh()
            .disable_x_mesh()
            .x_desc("task")
            .y_desc("share of the task's frames")
            .x_labels(n)
            .y_labels(14)
            .y_label_formatter(&|v| if *v <= 1.0001 { format!("{v:.1}") } else { String::new() })
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => ids.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .light_line_style(LIGHT.mix(0.6))
            .draw()?;
        // Each task's segment: success in its left half, wrong-target rate in its right half.
        let (left, mid, right) =
            (|i: usize| SegmentValue::Exact(i as u32), |i: usize| SegmentValue::CenterOf(i as u32), |i: usize| SegmentValue::Exact(i as u32 + 1));
        c.draw_series(rows.iter().enumerate().map(|(i, r)| Rectangle::new([(left(i), 0.0), (mid(i), r.1.clamp(0.0, 1.0))], GREEN_.filled())))?
            .label("success")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], GREEN_.filled()));
        c.draw_series(rows.iter().enumerate().map(|(i, r)| Rectangle::new([(mid(i), 0.0), (right(i), r.2.clamp(0.0, 1.0))], RED_.filled())))?
            .label("wrong-target rate")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], RED_.filled()));
        c.draw_series(rows.iter().enumerate().map(|(i, r)| Rectangle::new([(left(i), 0.0), (right(i), r.1.max(r.2).clamp(0.0, 1.0))], WHITE.stroke_width(3))))?;
        c.draw_series(DashedLineSeries::new([(left(0), 0.9), (right(n - 1), 0.9)], 8, 5, BLACK.stroke_width(1)))?
            .label("goal 0.9")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        series_legend(&mut c, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// `ocl.png`: (method, mean accuracy after each segment learned).
pub fn ocl_curves(curves: &[(String, Vec<f64>)], path: &Path) -> Result<(), PlotError> {
    let segments = curves.iter().map(|(_, c)| c.len()).max().unwrap_or(1).max(1) as u32;
    draw_png(path, (640, 400), |root| {
        root.fill(&WHITE)?;
        let lo = curves.iter().flat_map(|(_, c)| c.iter().copied()).fold(1.0f64, f64::min).min(0.5);
        let mut c = ChartBuilder::on(&root)
            .caption("OCL: accuracy on the segments seen so far", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(1u32..segments.max(2), (lo * 10.0).floor() / 10.0..1.0f64)?;
        c.configure_mesh().x_desc("segments learned").y_desc("mean accuracy").light_line_style(LIGHT.mix(0.6)).draw()?;
        for (k, (name, curve)) in curves.iter().enumerate() {
            let colour = CURVE_COLOURS[k % CURVE_COLOURS.len()];
            let points: Vec<(u32, f64)> = curve.iter().enumerate().map(|(i, a)| (i as u32 + 1, *a)).collect();
            c.draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            c.draw_series(points.into_iter().map(|p| Circle::new(p, 3, colour.filled())))?;
        }
        series_legend(&mut c, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::BBox;

    fn record(frame: u64, state: FrameState, gt: bool, out: bool) -> FrameRecord {
        let b = BBox { x: 10.0, y: 10.0, w: 20.0, h: 60.0 };
        FrameRecord {
            frame,
            gt: gt.then_some(b),
            output: out.then_some(b),
            output_track: None,
            state,
            confidence: (frame % 10) as f32 / 10.0,
            target_detected: None,
            decision: None,
            ignored: false,
        }
    }

    /// Pixels of exactly colour `c` in the PNG.
    fn count(path: &Path, c: RGBColor) -> usize {
        image::open(path).unwrap().to_rgb8().pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    /// Dark pixels (text and axes) in a rectangle of the PNG.
    fn ink(path: &Path, x: std::ops::Range<u32>, y: std::ops::Range<u32>) -> usize {
        let img = image::open(path).unwrap().to_rgb8();
        y.flat_map(|yy| x.clone().map(move |xx| (xx, yy))).filter(|&(xx, yy)| img.get_pixel(xx, yy).0.iter().all(|v| *v < 110)).count()
    }

    #[test]
    fn plots_have_their_bands_bars_and_text() {
        // RPF_PLOTS_OUT keeps the pictures to look at.
        let keep = std::env::var_os("RPF_PLOTS_OUT");
        let dir = keep.clone().map(std::path::PathBuf::from).unwrap_or_else(|| std::env::temp_dir().join(format!("rpf-plots-{}", std::process::id())));
        std::fs::create_dir_all(&dir).unwrap();
        let records: Vec<FrameRecord> = (0..300)
            .map(|i| {
                record(
                    i,
                    if i < 10 {
                        FrameState::InitialTraining
                    } else if i < 200 {
                        FrameState::Tracking
                    } else {
                        FrameState::Reidentifying
                    },
                    i < 250,
                    !(200..=260).contains(&i),
                )
            })
            .collect();
        let p = dir.join("confidence.png");
        confidence_timeline(&records, &[("δ_sw", 0.5), ("δ_reid", 0.7)], "test run", &p).unwrap();
        // Bands: tracking (190 of 300 frames) and wrong target (the 39 frames 261…299) in their colours.
        let (tracking, wrong) = (count(&p, GREEN_), count(&p, RED_));
        assert!(tracking > 3000, "{tracking} green pixels");
        assert!(wrong > 300, "{wrong} red pixels");
        assert!(count(&p, ORANGE) > 500, "re-identifying band and δ_reid line");
        // Text: the y-axis label area left of the bands and the legend below hold ink.
        assert!(ink(&p, 0..110, 40..150) > 50, "band names");
        assert!(ink(&p, 0..1200, 505..560) > 200, "colour legend");

        let b = dir.join("success.png");
        success_bars(&[("1".into(), 0.84, 0.0), ("3".into(), 0.13, 0.73), ("5".into(), 0.89, 0.0)], "OCL", &b).unwrap();
        assert!(count(&b, GREEN_) > 1000 && count(&b, RED_) > 500);
        let (w, h) = image::image_dimensions(&b).unwrap();
        assert!(ink(&b, 60..w, h - 40..h) > 30, "task ids and axis name under the bars");

        let o = dir.join("ocl.png");
        ocl_curves(&[("reservoir".into(), vec![0.6, 0.7, 0.8, 0.85]), ("none".into(), vec![0.6, 0.62, 0.61, 0.6])], &o).unwrap();
        assert!(count(&o, GREEN_) > 100 && count(&o, RED_) > 100);
        if keep.is_none() {
            std::fs::remove_dir_all(&dir).ok();
        }
    }
}
