//! `rpf eval orientation`: front/back at the hand-labelled PETS09 crops, read
//! where they were cut from: the track's orientation (pose, motion, time) and
//! the frame's pose alone, overall, per label set and per appearance group.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use rpf_camera::source::{open_source, SourceSpec};
use rpf_evaluation::lockstep::{LockstepFollower, ReidMode};
use rpf_evaluation::orientation_eval::{read_labels, readings_of_frame, OrientationReading, OrientationScore};
use rpf_perception::detection_file::DetectionFile;
use rpf_proto::{BBox, Orientation};

use crate::follow::MethodArgs;

#[derive(Debug, Clone, clap::Args)]
pub struct OrientationArgs {
    /// The PETS09 S2L1 folder (MOTChallenge layout; its gt names the labelled persons' boxes).
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub sequence: PathBuf,
    /// Crop labels (`<id>/<frame>.jpg,front|back,…`).
    #[arg(long, default_value = "tests/data/pets09_crop_labels.csv")]
    pub labels: PathBuf,
    /// Appearance groups per identity (`id,skin,hair`).
    #[arg(long, default_value = "tests/data/pets09_person_groups.csv")]
    pub groups: PathBuf,
    #[command(flatten)]
    pub method: MethodArgs,
    /// Output folder (`orientation.json`).
    #[arg(long)]
    pub out: PathBuf,
}

/// Everything the command measured.
#[derive(Debug, Clone)]
pub struct OrientationReport {
    pub readings: Vec<OrientationReading>,
    pub all: OrientationScore,
    pub by_set: BTreeMap<u8, OrientationScore>,
    /// (view, attribute, value) → score: skin for front crops, hair for back crops.
    pub by_group: BTreeMap<(String, String, String), OrientationScore>,
}

fn read_groups(path: &std::path::Path) -> anyhow::Result<BTreeMap<u64, (String, String)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = BTreeMap::new();
    for (i, l) in text.lines().enumerate() {
        if l.starts_with('#') || l.starts_with("id,") || l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').collect();
        anyhow::ensure!(f.len() == 3, "{}:{}: expected id,skin,hair", path.display(), i + 1);
        let id: u64 = f[0].parse().with_context(|| format!("{}:{}: id {:?}", path.display(), i + 1, f[0]))?;
        out.insert(id, (f[1].to_string(), f[2].to_string()));
    }
    Ok(out)
}

/// Runs perception and the tracker over the sequence (from the evaluation cache when it has them).
pub fn measure(a: &OrientationArgs) -> anyhow::Result<OrientationReport> {
    let labels = read_labels(&a.labels)?;
    let groups = read_groups(&a.groups)?;
    let gt_rows =
        rpf_motchallenge::read_mot_file(&a.sequence.join("gt/gt.txt")).with_context(|| format!("reading {}", a.sequence.join("gt/gt.txt").display()))?;
    let gt: BTreeMap<(u64, u64), BBox> =
        gt_rows.iter().map(|r| ((r.id as u64, r.frame as u64 - 1), BBox { x: r.x as f32, y: r.y as f32, w: r.w as f32, h: r.h as f32 })).collect();
    let source = a.sequence.display().to_string();
    let setup = crate::follow::setup(ReidMode::None, &a.method)?;
    let dets = match &a.method.detections {
        Some(p) => Some(DetectionFile::load(p).with_context(|| format!("--detections {}", p.display()))?),
        None => None,
    };
    let spec = SourceSpec::parse(&source)?;
    let info = open_source(&spec, &Default::default()).with_context(|| format!("opening {source}"))?.info().clone();
    let total = info.frames.context("the sequence's frame count is unknown")?;
    let last = labels.iter().map(|l| l.frame).max().unwrap_or(0) + 1;
    let key = crate::follow::sequence_key(&source, &setup, a.method.detections.as_deref(), total)?;
    let mut follower = LockstepFollower::new(&setup, dets.is_none(), Some((key, total as usize)))?;
    follower.describe_every_frame()?;
    let mut src = follower.needs_images().then(|| open_source(&spec, &Default::default())).transpose()?;
    let mut readings = Vec::new();
    // The whole sequence, so that the cache it builds serves `rpf eval pets09` too.
    let mut progress = rpf_runtime::progress::Progress::new("orientation", total, "frames");
    for frame in 0..total {
        let image = match src.as_mut() {
            Some(s) => match s.next_frame()? {
                Some(p) => Some(crate::follow::rgb(p)?),
                None => break,
            },
            None => None,
        };
        let boxes = dets.as_ref().map(|d| d.boxes(frame));
        let (tracks, _) = follower.tracks(frame, image.as_ref(), boxes)?;
        if frame < last {
            readings.extend(readings_of_frame(&labels, frame, &tracks, &gt));
        }
        progress.set(frame + 1);
    }
    progress.finish();
    if let Some(p) = follower.save_cache(total as usize)? {
        tracing::info!(path = %p.display(), "wrote the sequence cache");
    }
    let all = OrientationScore::of(&readings);
    let mut by_set: BTreeMap<u8, Vec<&OrientationReading>> = BTreeMap::new();
    let mut by_group: BTreeMap<(String, String, String), Vec<&OrientationReading>> = BTreeMap::new();
    for r in &readings {
        by_set.entry(r.label.set).or_default().push(r);
        let (skin, hair) = groups.get(&r.label.person).with_context(|| format!("person {} has no row in {}", r.label.person, a.groups.display()))?;
        // Skin shows from the front, hair from behind.
        let (attr, value) = if r.label.orientation == Orientation::Front { ("skin", skin) } else { ("hair", hair) };
        by_group.entry((format!("{:?}", r.label.orientation).to_lowercase(), attr.to_string(), value.clone())).or_default().push(r);
    }
    Ok(OrientationReport {
        all,
        by_set: by_set.into_iter().map(|(k, v)| (k, OrientationScore::of(v))).collect(),
        by_group: by_group.into_iter().map(|(k, v)| (k, OrientationScore::of(v))).collect(),
        readings,
    })
}

fn line(name: &str, s: &OrientationScore) -> String {
    format!(
        "{name:<22} {:>4} tracked {:>3} untracked   track {:.3} ({} unknown)   pose alone {:.3}",
        s.tracked,
        s.untracked,
        s.track_accuracy(),
        s.track_unknown,
        s.detection_accuracy()
    )
}

pub fn run(a: OrientationArgs) -> anyhow::Result<ExitCode> {
    let r = measure(&a)?;
    println!(
        "orientation at the labelled crops ({}), keypoint model {}",
        a.labels.display(),
        crate::follow::setup(ReidMode::None, &a.method)?.perception.keypoint_model
    );
    println!("{}", line("all", &r.all));
    for (set, s) in &r.by_set {
        println!("{}", line(&format!("set {set}"), s));
    }
    for ((view, attr, value), s) in &r.by_group {
        println!("{}", line(&format!("{view}, {attr} {value}"), s));
    }
    let misses: Vec<String> = r
        .readings
        .iter()
        .filter(|x| x.track.is_some_and(|t| t != x.label.orientation))
        .map(|x| format!("{} ({:?} read {:?})", x.label.crop, x.label.orientation, x.track.unwrap_or_default()))
        .collect();
    println!("track misses: {}", misses.join(", "));
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let score = |s: &OrientationScore| serde_json::json!({"tracked": s.tracked, "untracked": s.untracked, "track_accuracy": s.track_accuracy(), "track_unknown": s.track_unknown, "pose_accuracy": s.detection_accuracy()});
    let json = serde_json::json!({
        "all": score(&r.all),
        "by_set": r.by_set.iter().map(|(k, s)| (k.to_string(), score(s))).collect::<serde_json::Map<_, _>>(),
        "by_group": r.by_group.iter().map(|((v, a, x), s)| (format!("{v} {a} {x}"), score(s))).collect::<serde_json::Map<_, _>>(),
        "readings": r.readings.iter().map(|x| serde_json::json!({"crop": x.label.crop, "label": format!("{:?}", x.label.orientation), "track": x.track.map(|o| format!("{o:?}")), "pose": x.detection.map(|o| format!("{o:?}"))})).collect::<Vec<_>>(),
    });
    let p = a.out.join("orientation.json");
    std::fs::write(&p, serde_json::to_string_pretty(&json)?).with_context(|| format!("writing {}", p.display()))?;
    println!("wrote {}", p.display());
    Ok(ExitCode::SUCCESS)
}
