//! MOTChallenge sequence folder: `seqinfo.ini` (frame rate, size, length) and `img1/NNNNNN.jpg`.

use std::path::{Path, PathBuf};

use super::{image_folder::FileList, FrameSource, Pixels, SourceError, SourceInfo};

pub struct MotSource {
    info: SourceInfo,
    files: FileList,
}

/// The `[Sequence]` keys rpf uses from `seqinfo.ini`.
#[derive(Debug, Clone, PartialEq)]
pub struct SeqInfo {
    pub name: String,
    pub im_dir: String,
    pub frame_rate: f64,
    pub seq_length: u64,
    pub width: u32,
    pub height: u32,
    pub im_ext: String,
}

impl SeqInfo {
    pub fn read(path: &Path) -> Result<SeqInfo, SourceError> {
        let text = std::fs::read_to_string(path).map_err(|e| SourceError::open_because(path.display(), "cannot read it", e))?;
        let get = |key: &str| -> Result<String, SourceError> {
            text.lines()
                .filter_map(|l| l.split_once('='))
                .find(|(k, _)| k.trim().eq_ignore_ascii_case(key))
                .map(|(_, v)| v.trim().to_string())
                .ok_or_else(|| SourceError::open(path.display(), format!("missing key {key}")))
        };
        let num = |key: &str| -> Result<f64, SourceError> {
            let v = get(key)?;
            v.parse::<f64>().map_err(|_| SourceError::open(path.display(), format!("key {key} = {v:?} is not a number")))
        };
        Ok(SeqInfo {
            name: get("name").unwrap_or_default(),
            im_dir: get("imDir").unwrap_or_else(|_| "img1".into()),
            frame_rate: num("frameRate")?,
            seq_length: num("seqLength")? as u64,
            width: num("imWidth")? as u32,
            height: num("imHeight")? as u32,
            im_ext: get("imExt").unwrap_or_else(|_| ".jpg".into()),
        })
    }
}

impl MotSource {
    pub fn open(dir: &Path) -> Result<MotSource, SourceError> {
        let seq = SeqInfo::read(&dir.join("seqinfo.ini"))?;
        let files: Vec<PathBuf> = (1..=seq.seq_length).map(|i| dir.join(&seq.im_dir).join(format!("{i:06}{}", seq.im_ext))).collect();
        if let Some(missing) = files.iter().find(|f| !f.is_file()) {
            return Err(SourceError::open(dir.display(), format!("seqinfo.ini lists {} frames but {} is missing", seq.seq_length, missing.display())));
        }
        Ok(MotSource {
            info: SourceInfo {
                description: dir.display().to_string(),
                width: seq.width,
                height: seq.height,
                fps: seq.frame_rate,
                frames: Some(seq.seq_length),
                live: false,
            },
            files: FileList::new(files),
        })
    }
}

impl FrameSource for MotSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Result<Option<Pixels>, SourceError> {
        self.files.next_frame()
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        self.files.rewind();
        Ok(())
    }
}
