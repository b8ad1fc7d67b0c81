//! The followed person's ground truth, per 0-based frame, from any of three formats:
//!
//! - MOTChallenge `gt.txt` plus a target id (`frame,id,x,y,w,h,flag,…`, 1-based frames; flag 0 rows are ignored: not scored as present nor as absent);
//! - the OCLReID dataset's `labels.txt`: `frame x1 y1 w h` per line, 0-based frames, pixels, `0 0 0 0` = absent;
//! - TPT-Bench JSON: `{timestamp: {"is_exist": bool, "bbox": [x, y, w, h]}}`, frames in timestamp order.

use std::path::Path;

use rpf_proto::BBox;

/// The most frames a label file may describe (about 92 hours at 30 fps): labels are held per frame,
/// so a corrupt frame number (MOTChallenge's are u32) must be an error, not a 80 GB allocation.
pub const MAX_FRAMES: usize = 10_000_000;

#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    #[error("labels {path}")]
    File {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("labels {path}: {reason}")]
    Content { path: String, reason: String },
    #[error(transparent)]
    Mot(#[from] rpf_motchallenge::MotError),
    #[error("{path}:{line}: {reason}")]
    Line { path: String, line: usize, reason: String },
}

/// Where the target is in each frame (`None`: absent).
#[derive(Debug, Clone, PartialEq)]
pub struct TargetLabels {
    pub frames: Vec<Option<BBox>>,
    /// Frames not scored either way: MOTChallenge rows of the target with flag 0
    /// (annotated, but marked "do not count": the person is there, barely visible).
    pub ignored: std::collections::BTreeSet<usize>,
}

impl TargetLabels {
    pub fn first_present(&self) -> Option<usize> {
        self.frames.iter().position(Option::is_some)
    }

    pub fn get(&self, frame: usize) -> Option<BBox> {
        self.frames.get(frame).copied().flatten()
    }

    /// Whether this frame is left out of the scores (see [`TargetLabels::ignored`]).
    pub fn is_ignored(&self, frame: usize) -> bool {
        self.ignored.contains(&frame)
    }

    fn set(&mut self, frame: usize, b: Option<BBox>) {
        if self.frames.len() <= frame {
            self.frames.resize(frame + 1, None);
        }
        self.frames[frame] = b;
    }
}

fn read(path: &Path) -> Result<String, LabelError> {
    std::fs::read_to_string(path).map_err(|source| LabelError::File { path: path.display().to_string(), source })
}

/// MOTChallenge ground truth of one identity.
pub fn mot_gt(path: &Path, target_id: u64) -> Result<TargetLabels, LabelError> {
    let rows = rpf_motchallenge::read_mot_file(path)?;
    let mut labels = TargetLabels { frames: Vec::new(), ignored: Default::default() };
    // (The reader refuses frame 0 and non-finite values.)
    if let Some(r) = rows.iter().find(|r| r.frame as usize > MAX_FRAMES) {
        return Err(LabelError::Content {
            path: path.display().to_string(),
            reason: format!("frame {} of id {}: MOTChallenge frames are 1 … {MAX_FRAMES}", r.frame, r.id),
        });
    }
    let last = rows.iter().map(|r| r.frame).max().unwrap_or(0) as usize;
    labels.frames.resize(last, None);
    let mut found = false;
    for r in rows.iter().filter(|r| r.id == target_id as i64) {
        if r.score == 0.0 {
            // Flag 0: neither present nor absent for scoring.
            labels.ignored.insert(r.frame as usize - 1);
            continue;
        }
        found = true;
        labels.set(r.frame as usize - 1, Some(BBox { x: r.x as f32, y: r.y as f32, w: r.w as f32, h: r.h as f32 }));
    }
    if !found {
        return Err(LabelError::Content { path: path.display().to_string(), reason: format!("no counted rows of id {target_id}") });
    }
    Ok(labels)
}

/// The OCLReID dataset's `labels.txt`.
pub fn oclreid(path: &Path) -> Result<TargetLabels, LabelError> {
    parse_oclreid(&read(path)?, &path.display().to_string())
}

pub fn parse_oclreid(text: &str, origin: &str) -> Result<TargetLabels, LabelError> {
    let mut labels = TargetLabels { frames: Vec::new(), ignored: Default::default() };
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |reason: String| LabelError::Line { path: origin.to_string(), line: i + 1, reason };
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 5 {
            return Err(err(format!("expected `frame x1 y1 w h`, got {} fields", f.len())));
        }
        let frame: usize = f[0].parse().map_err(|_| err(format!("frame {:?} is not a non-negative integer", f[0])))?;
        if frame >= MAX_FRAMES {
            return Err(err(format!("frame {frame} is beyond the {MAX_FRAMES} frames a label file may describe")));
        }
        let v: Vec<f32> = f[1..]
            .iter()
            .map(|x| x.parse::<f32>().ok().filter(|v| v.is_finite()).ok_or_else(|| err(format!("{x:?} is not a finite number"))))
            .collect::<Result<_, _>>()?;
        let b = (v.iter().any(|x| *x != 0.0)).then(|| BBox { x: v[0], y: v[1], w: v[2], h: v[3] });
        if let Some(b) = b {
            if b.w <= 0.0 || b.h <= 0.0 {
                return Err(err(format!("box {}×{} has no area", b.w, b.h)));
            }
        }
        labels.set(frame, b);
    }
    Ok(labels)
}

/// TPT-Bench JSON.
pub fn tpt_json(path: &Path) -> Result<TargetLabels, LabelError> {
    parse_tpt_json(&read(path)?, &path.display().to_string())
}

pub fn parse_tpt_json(text: &str, origin: &str) -> Result<TargetLabels, LabelError> {
    let err = |reason: String| LabelError::Content { path: origin.to_string(), reason };
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| LabelError::Line { path: origin.to_string(), line: e.line(), reason: e.to_string() })?;
    let obj = v.as_object().ok_or_else(|| err("expected an object of timestamps".into()))?;
    let mut entries: Vec<(f64, &serde_json::Value, &String)> = Vec::new();
    for (k, e) in obj {
        let t: f64 = k.parse().map_err(|_| err(format!("timestamp {k:?} is not a number")))?;
        entries.push((t, e, k));
    }
    entries.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut labels = TargetLabels { frames: Vec::with_capacity(entries.len()), ignored: Default::default() };
    for (_, e, k) in entries {
        let exists = e["is_exist"].as_bool().ok_or_else(|| err(format!("timestamp {k}: is_exist missing or not a bool")))?;
        let b = if exists {
            let bb = e["bbox"].as_array().filter(|a| a.len() == 4).ok_or_else(|| err(format!("timestamp {k}: bbox must be [x, y, w, h]")))?;
            let n: Vec<f32> = bb
                .iter()
                .map(|x| x.as_f64().map(|x| x as f32))
                .collect::<Option<_>>()
                .ok_or_else(|| err(format!("timestamp {k}: bbox values must be numbers")))?;
            if !n.iter().all(|v| v.is_finite()) {
                return Err(err(format!("timestamp {k}: bbox values must be finite")));
            }
            Some(BBox { x: n[0], y: n[1], w: n[2], h: n[3] })
        } else {
            None
        };
        labels.frames.push(b);
    }
    Ok(labels)
}

/// Labels from `path`: TPT-Bench for `.json`, MOTChallenge when a target id is given, else OCLReID.
pub fn load(path: &Path, target_id: Option<u64>) -> Result<TargetLabels, LabelError> {
    if path.extension().is_some_and(|e| e == "json") {
        return tpt_json(path);
    }
    match target_id {
        Some(id) => mot_gt(path, id),
        None => oclreid(path),
    }
}

/// The PETS09 following tasks: every identity with at least `min_frames` counted frames.
pub fn following_tasks(gt: &Path, min_frames: usize) -> Result<Vec<u64>, LabelError> {
    let rows = rpf_motchallenge::read_mot_file(gt)?;
    let mut counts = std::collections::BTreeMap::<i64, usize>::new();
    for r in rows.iter().filter(|r| r.score != 0.0) {
        *counts.entry(r.id).or_default() += 1;
    }
    Ok(counts.into_iter().filter(|(_, n)| *n >= min_frames).map(|(id, _)| id as u64).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
    }

    #[test]
    fn each_format_parses_from_a_file() {
        let o = oclreid(&data("labels.txt")).unwrap();
        assert_eq!(o.frames.len(), 5);
        assert_eq!(o.get(0), Some(BBox { x: 10.0, y: 20.0, w: 30.0, h: 60.0 }));
        assert_eq!(o.get(2), None, "0 0 0 0 is absent");
        assert_eq!(o.first_present(), Some(0));
        let t = tpt_json(&data("tpt.json")).unwrap();
        assert_eq!(t.frames.len(), 3);
        assert_eq!(t.get(0), Some(BBox { x: 1.0, y: 2.0, w: 3.0, h: 4.0 }), "timestamps sorted numerically");
        assert_eq!(t.get(1), None);
        let m = mot_gt(&data("gt.txt"), 2).unwrap();
        assert_eq!(m.frames.len(), 3);
        assert_eq!(m.get(0), None);
        assert_eq!(m.get(1), Some(BBox { x: 5.0, y: 6.0, w: 7.0, h: 8.0 }));
        assert_eq!(m.get(2), None, "flag 0 rows are not counted");
        assert!(m.is_ignored(2) && !m.is_ignored(0) && !m.is_ignored(1), "flag 0 rows are ignored, not absent");
        assert!(load(&data("tpt.json"), None).is_ok() && load(&data("gt.txt"), Some(2)).is_ok());
        let e = mot_gt(&data("gt.txt"), 9).unwrap_err().to_string();
        assert!(e.contains("gt.txt") && e.contains("id 9"), "{e}");
    }

    #[test]
    fn a_malformed_line_names_file_and_line() {
        let e = parse_oclreid("0 1 2 3 4\n1 1 2 x 4\n", "labels.txt").unwrap_err().to_string();
        assert_eq!(e, "labels.txt:2: \"x\" is not a finite number");
        let e = parse_oclreid("0 1 2 3 4\n1 NaN 2 3 4\n", "labels.txt").unwrap_err().to_string();
        assert_eq!(e, "labels.txt:2: \"NaN\" is not a finite number");
        // A huge frame number is an error, not a multi-gigabyte allocation.
        let e = parse_oclreid("4000000000 1 2 3 4\n", "labels.txt").unwrap_err().to_string();
        assert!(e.starts_with("labels.txt:1: frame 4000000000 is beyond"), "{e}");
        let dir = std::env::temp_dir().join(format!("rpf-labels-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, text, want) in [
            ("huge.txt", "1,2,5,6,7,8,1,1,1\n4294967295,2,5,6,7,8,1,1,1\n", "frame 4294967295 of id 2"),
            ("zero.txt", "0,2,5,6,7,8,1,1,1\n", "frame 0"),
            ("nan.txt", "1,2,nan,6,7,8,1,1,1\n", "not a number"),
        ] {
            std::fs::write(dir.join(name), text).unwrap();
            let e = mot_gt(&dir.join(name), 2).map(|_| ()).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(want), "{name}: {e}");
        }
        std::fs::remove_dir_all(&dir).ok();
        let e = parse_oclreid("0 1 2 3\n", "labels.txt").unwrap_err().to_string();
        assert!(e.starts_with("labels.txt:1: expected"), "{e}");
        let e = parse_tpt_json("{\"1.0\": {\"is_exist\": true, \"bbox\": [1, 2]}}", "t.json").unwrap_err().to_string();
        assert!(e.contains("t.json") && e.contains("bbox"), "{e}");
        let e = parse_tpt_json("{\n\"1.0\": oops}", "t.json").unwrap_err().to_string();
        assert!(e.starts_with("t.json:2:"), "{e}");
    }
}
