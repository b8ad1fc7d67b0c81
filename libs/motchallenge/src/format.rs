//! MOTChallenge text files: one box per line, `frame,id,x,y,w,h,score[,…]`,
//! 1-based frames, top-left corner and size in pixels. In ground truth the
//! 7th column is the "counted" flag; in detections, the score (id is -1).

use std::io::Write;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotRow {
    pub frame: u32,
    pub id: i64,
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
    /// Score (detections, results) or the counted flag (ground truth).
    pub score: f64,
}

impl MotRow {
    pub fn tlbr(&self) -> [f64; 4] {
        [self.x, self.y, self.x + self.w, self.y + self.h]
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MotError {
    #[error("{path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {reason}")]
    Line { path: String, line: usize, reason: String },
}

/// Parses MOT text; `origin` names it in errors. Blank lines are skipped.
pub fn parse_mot(text: &str, origin: &str) -> Result<Vec<MotRow>, MotError> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let bad = |reason: String| MotError::Line { path: origin.to_string(), line: i + 1, reason };
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() < 6 {
            return Err(bad(format!("{} fields, expected at least 6 (frame,id,x,y,w,h[,score,…])", fields.len())));
        }
        let num = |k: usize, name: &str| -> Result<f64, MotError> {
            fields[k].parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| bad(format!("{name} {:?} is not a number", fields[k])))
        };
        let frame = num(0, "frame")?;
        if frame < 1.0 || frame.fract() != 0.0 {
            return Err(bad(format!("frame {frame} is not a 1-based frame number")));
        }
        let row = MotRow {
            frame: frame as u32,
            id: num(1, "id")? as i64,
            x: num(2, "x")?,
            y: num(3, "y")?,
            w: num(4, "w")?,
            h: num(5, "h")?,
            score: if fields.len() > 6 { num(6, "score")? } else { 1.0 },
        };
        if row.w < 0.0 || row.h < 0.0 {
            return Err(bad(format!("negative box size {}×{}", row.w, row.h)));
        }
        rows.push(row);
    }
    Ok(rows)
}

pub fn read_mot_file(path: &Path) -> Result<Vec<MotRow>, MotError> {
    let text = std::fs::read_to_string(path).map_err(|source| MotError::Io { path: path.display().to_string(), source })?;
    parse_mot(&text, &path.display().to_string())
}

/// Writes tracker results as `frame,id,x,y,w,h,score,-1,-1,-1` with 2 decimals
/// (the reference ByteTrack's format).
pub fn write_mot_rows(rows: &[MotRow], out: &mut impl Write) -> std::io::Result<()> {
    for r in rows {
        writeln!(out, "{},{},{:.2},{:.2},{:.2},{:.2},{},-1,-1,-1", r.frame, r.id, r.x, r.y, r.w, r.h, fmt_score(r.score))?;
    }
    Ok(())
}

fn fmt_score(s: f64) -> String {
    if s.fract() == 0.0 {
        format!("{}", s as i64)
    } else {
        format!("{s:.2}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_gt_and_det_lines() {
        let rows = parse_mot("1,9,499,158,31.03,75.17,1,-1,-1,-1\n\n2,-1,1.5,2,3,4,0.99\n", "x.txt").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].id, 9);
        assert_eq!(rows[1].score, 0.99);
        let want = [499.0, 158.0, 530.03, 233.17];
        assert!(rows[0].tlbr().iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9));
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        for (text, want) in [
            ("1,1,1,1,1,1,1\n1,2,3\n", "x.txt:2: 3 fields"),
            ("1,1,a,1,1,1,1\n", "x.txt:1: x \"a\""),
            ("0,1,1,1,1,1,1\n", "x.txt:1: frame 0"),
            ("1,1,1,1,-1,1,1\n", "x.txt:1: negative"),
        ] {
            let e = parse_mot(text, "x.txt").unwrap_err().to_string();
            assert!(e.starts_with(want), "{e}");
        }
    }
}
