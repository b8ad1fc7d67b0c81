//! A folder of still images (JPEG or PNG), played in file-name order.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use super::{FrameSource, Pixels, SourceError, SourceInfo};

pub struct ImageFolderSource {
    info: SourceInfo,
    files: FileList,
}

/// Image files played in order: what the image-folder and MOT sources share.
pub(crate) struct FileList {
    files: Vec<PathBuf>,
    next: usize,
}

impl FileList {
    pub(crate) fn new(files: Vec<PathBuf>) -> Self {
        FileList { files, next: 0 }
    }

    pub(crate) fn next_frame(&mut self) -> Result<Option<Pixels>, SourceError> {
        let Some(path) = self.files.get(self.next) else { return Ok(None) };
        let pixels = read_image(path, self.next as u64)?;
        self.next += 1;
        Ok(Some(pixels))
    }

    pub(crate) fn rewind(&mut self) {
        self.next = 0;
    }
}

fn is_image(p: &Path) -> bool {
    matches!(p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(), Some("jpg" | "jpeg" | "png"))
}

/// Reads one image: JPEG files stay JPEG (their size read from the header), others are decoded.
pub(crate) fn read_image(path: &Path, index: u64) -> Result<Pixels, SourceError> {
    let bytes = std::fs::read(path).map_err(|e| SourceError::read_because(path.display(), index, "cannot read it", e))?;
    let reader = image::ImageReader::new(Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| SourceError::read_because(path.display(), index, "cannot tell its format", e))?;
    if reader.format() == Some(image::ImageFormat::Jpeg) {
        let (width, height) = reader.into_dimensions().map_err(|e| SourceError::read_because(path.display(), index, "not a readable JPEG", e))?;
        return Ok(Pixels::Jpeg { width, height, data: bytes });
    }
    let img = reader.decode().map_err(|e| SourceError::read_because(path.display(), index, "not a readable image", e))?.into_rgb8();
    Ok(Pixels::Rgb { width: img.width(), height: img.height(), data: img.into_raw() })
}

impl ImageFolderSource {
    pub fn open(dir: &Path, fps: f64) -> Result<ImageFolderSource, SourceError> {
        let entries = std::fs::read_dir(dir).map_err(|e| SourceError::open_because(dir.display(), "cannot list the folder", e))?;
        let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| is_image(p)).collect();
        files.sort();
        let Some(first) = files.first() else {
            return Err(SourceError::open(dir.display(), "no .jpg, .jpeg or .png files in this folder"));
        };
        let (width, height) = match read_image(first, 0)? {
            Pixels::Jpeg { width, height, .. } | Pixels::Rgb { width, height, .. } => (width, height),
        };
        Ok(ImageFolderSource {
            info: SourceInfo { description: dir.display().to_string(), width, height, fps, frames: Some(files.len() as u64), live: false },
            files: FileList::new(files),
        })
    }
}

impl FrameSource for ImageFolderSource {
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
