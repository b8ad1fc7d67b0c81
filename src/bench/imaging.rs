//! The resamplers on the frame path, on real PETS09 frames and boxes: YOLOX's
//! letterbox resize (perception, per frame), BlazePose's square crop
//! (perception, per person) and the ReID patch (reid, per track), each against
//! its plain per-pixel form (`rpf_imaging::reference`) in the same run,
//! alternating, and checked equal to the bit.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rpf_imaging::patch::{crop_resize, RgbView};
use rpf_imaging::reference;
use rpf_imaging::rgb::{resize_bilinear, sample_square, RgbImage};
use rpf_proto::BBox;

use super::median;

#[derive(Debug, Clone, clap::Args)]
pub struct ImagingBenchArgs {
    /// A MOTChallenge sequence folder (`img1/`, `gt/gt.txt`).
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub mot: PathBuf,
    /// Frames, from the first.
    #[arg(long, default_value_t = 20)]
    pub frames: usize,
    #[arg(long)]
    pub json: bool,
}

/// ms of the fast and the plain form per call, and whether every output matched.
#[derive(Default)]
struct Timed {
    fast: Vec<f64>,
    plain: Vec<f64>,
    identical: usize,
    calls: usize,
}

impl Timed {
    fn time<T: PartialEq>(&mut self, fast: impl FnOnce() -> T, plain: impl FnOnce() -> T) {
        let t = Instant::now();
        let a = std::hint::black_box(fast());
        self.fast.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let b = std::hint::black_box(plain());
        self.plain.push(t.elapsed().as_secs_f64() * 1e3);
        self.calls += 1;
        self.identical += usize::from(a == b);
    }
}

/// BlazePose's input: the square around the box (1.25 × its longer side), 256², RGB / 255.
fn keypoint_input(sample: impl Fn(&RgbImage, f64, f64, f64, usize, &mut dyn FnMut(usize, usize, [f32; 3])), img: &RgbImage, b: &BBox) -> Vec<u32> {
    const SIZE: usize = 256;
    let side = (b.w.max(b.h) * 1.25) as f64;
    let (x0, y0) = ((b.x + b.w / 2.0) as f64 - side / 2.0, (b.y + b.h / 2.0) as f64 - side / 2.0);
    let mut input = vec![0u32; SIZE * SIZE * 3];
    sample(img, x0, y0, side, SIZE, &mut |x, y, rgb| {
        let i = (y * SIZE + x) * 3;
        for c in 0..3 {
            input[i + c] = (rgb[c] / 255.0).to_bits();
        }
    });
    input
}

pub fn run(args: ImagingBenchArgs) -> anyhow::Result<ExitCode> {
    let gt_path = args.mot.join("gt/gt.txt");
    let gt = rpf_motchallenge::read_mot_file(&gt_path).with_context(|| format!("reading {}", gt_path.display()))?;
    let (mut letterbox, mut square, mut patch) = (Timed::default(), Timed::default(), Timed::default());
    let mut size = (0, 0);
    for frame in 1..=args.frames as u32 {
        let path = args.mot.join(format!("img1/{frame:06}.jpg"));
        let img = RgbImage::open(&path).with_context(|| format!("reading {}", path.display()))?;
        size = (img.width, img.height);
        // YOLOX-nano's 416×416 input, the frame scaled to fit (as the detector does).
        let r = (416.0 / img.height as f64).min(416.0 / img.width as f64);
        let (rw, rh) = ((img.width as f64 * r) as usize, (img.height as f64 * r) as usize);
        letterbox.time(|| resize_bilinear(&img, rw, rh), || reference::resize_bilinear(&img, rw, rh));
        let view = RgbView { width: img.width, height: img.height, data: &img.data };
        for row in gt.iter().filter(|g| g.frame == frame) {
            let b = BBox { x: row.x as f32, y: row.y as f32, w: row.w as f32, h: row.h as f32 };
            square.time(
                || keypoint_input(|i, x, y, s, n, put| sample_square(i, x, y, s, n, put), &img, &b),
                || keypoint_input(|i, x, y, s, n, put| reference::sample_square(i, x, y, s, n, put), &img, &b),
            );
            patch.time(|| crop_resize(view, &b, 128, 256), || reference::crop_resize(view, &b, 128, 256));
        }
    }
    let rows = [
        ("letterbox resize (per frame)", format!("{}x{} → 416 wide", size.0, size.1), &letterbox),
        ("keypoint square crop (per person)", "256x256".to_string(), &square),
        ("ReID patch (per track)", "128x256".to_string(), &patch),
    ];
    println!("resamplers on {} ({} frames), fast against plain, alternating; medians", args.mot.display(), args.frames);
    println!("{:<34} {:>18} {:>7} {:>10} {:>11} {:>7} {:>10}", "STAGE", "SIZE", "CALLS", "FAST ms", "PLAIN ms", "RATIO", "IDENTICAL");
    for (name, size, t) in &rows {
        let ratio = median(t.plain.iter().zip(&t.fast).map(|(p, f)| p / f).collect());
        println!(
            "{name:<34} {size:>18} {:>7} {:>10.3} {:>11.3} {ratio:>6.2}x {:>10}",
            t.calls,
            median(t.fast.clone()),
            median(t.plain.clone()),
            format!("{}/{}", t.identical, t.calls)
        );
    }
    let all_identical = rows.iter().all(|(_, _, t)| t.identical == t.calls);
    if args.json {
        let key = |t: &Timed| {
            serde_json::json!({
                "fast_ms": median(t.fast.clone()),
                "plain_ms": median(t.plain.clone()),
                "ratio": median(t.plain.iter().zip(&t.fast).map(|(p, f)| p / f).collect()),
                "calls": t.calls,
                "identical": t.identical,
            })
        };
        let v = serde_json::json!({
            "letterbox": key(&letterbox),
            "keypoint_square": key(&square),
            "reid_patch": key(&patch),
            "frames": args.frames,
        });
        println!("{v}");
    }
    if !all_identical {
        anyhow::bail!("a fast resampler's output differs from its plain form (IDENTICAL column)");
    }
    Ok(ExitCode::SUCCESS)
}
