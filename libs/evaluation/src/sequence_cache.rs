//! What does not change between evaluation runs of one sequence, cached on
//! disk: the tracker's output per frame (perception, keypoints included, then
//! tracking, are deterministic for a given source, detection file and config)
//! and, per frame, the pretrained extractor's part features of every track
//! (they depend only on the frame, the track boxes and the weights). A PETS09
//! table then runs perception once per sequence instead of once per task and
//! method, and the fixed-extractor rows need no pixels at all.
//!
//! The key hashes everything the cached values depend on: the source, the
//! detection file's bytes, the perception, tracker and reid configs, and
//! [`CACHE_FORMAT`] (bump it when perception, tracking or the features change
//! in code). A file under another key, or one that does not read, is ignored
//! and rebuilt (state-file format: checksummed, written atomically).

use std::path::{Path, PathBuf};

use rpf_proto::{BBox, Tracks};
use rpf_reid::part_features::PartFeatures;
use serde::{Deserialize, Serialize};

/// Bump when code changes what perception, the tracker or the extractor produce.
pub const CACHE_FORMAT: u32 = 3;
const MAGIC: &[u8; 8] = b"RPFSEQC1";

/// One frame as the tracker gave it, with the pretrained features once computed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CachedFrame {
    pub tracks: Tracks,
    /// Every person box the tracker was given.
    pub detections: Vec<BBox>,
    /// Part features of `tracks` with the pretrained weights (version 0), in track order.
    pub features: Option<Vec<PartFeatures>>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SequenceCache {
    pub key: u64,
    pub frames: Vec<CachedFrame>,
    /// Frames whose features were added since the cache was read (it needs writing).
    #[serde(skip)]
    pub dirty: bool,
}

/// The cache key: a hash of every input the cached values depend on.
pub fn cache_key(parts: &[&str]) -> u64 {
    let mut text = format!("format {CACHE_FORMAT}\n");
    for p in parts {
        text.push_str(p);
        text.push('\n');
    }
    xxhash_rust::xxh3::xxh3_64(text.as_bytes())
}

/// Where the cache of `key` lives under `dir`.
pub fn cache_path(dir: &Path, key: u64) -> PathBuf {
    dir.join(format!("sequence-{key:016x}.bin"))
}

impl SequenceCache {
    /// The cache for `key` in `dir`, if one reads and covers at least `frames` frames.
    pub fn load(dir: &Path, key: u64, frames: usize) -> Option<SequenceCache> {
        let path = cache_path(dir, key);
        if !path.exists() {
            return None;
        }
        let read =
            rpf_runtime::state_file::read(&path, MAGIC, "an rpf sequence cache").and_then(|p| rpf_runtime::state_file::decode::<SequenceCache>(&path, &p));
        match read {
            Ok(c) if c.key == key && c.frames.len() >= frames => Some(c),
            Ok(_) => None,
            Err(e) => {
                tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "ignoring an evaluation cache that does not read; rebuilding it");
                None
            }
        }
    }

    pub fn save(&self, dir: &Path) -> Result<PathBuf, rpf_runtime::state_file::StateFileError> {
        let path = cache_path(dir, self.key);
        std::fs::create_dir_all(dir).map_err(|e| rpf_runtime::state_file::StateFileError::io(dir, e))?;
        let payload = rpf_runtime::state_file::encode(&path, self)?;
        rpf_runtime::state_file::write(&path, MAGIC, &payload)?;
        Ok(path)
    }
}

/// The default cache folder: `$RPF_EVAL_CACHE`, else `$RPF_CACHE/eval`, else `~/.cache/rpf/eval`.
pub fn default_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("RPF_EVAL_CACHE") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("RPF_CACHE") {
        return PathBuf::from(d).join("eval");
    }
    PathBuf::from(std::env::var_os("HOME").unwrap_or_else(|| "/root".into())).join(".cache/rpf/eval")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cache_reads_back_under_its_key_only_and_a_corrupt_one_is_ignored() {
        let dir = std::env::temp_dir().join(format!("rpf-seqcache-{}", std::process::id()));
        let key = cache_key(&["a", "b"]);
        assert_ne!(key, cache_key(&["a", "c"]));
        let frame = CachedFrame { tracks: Tracks::default(), detections: vec![BBox { x: 1.0, y: 2.0, w: 3.0, h: 4.0 }], features: None };
        let c = SequenceCache { key, frames: vec![frame.clone(), frame], dirty: false };
        c.save(&dir).unwrap();
        assert_eq!(SequenceCache::load(&dir, key, 2).unwrap().frames.len(), 2);
        assert!(SequenceCache::load(&dir, key, 3).is_none(), "too short for 3 frames");
        assert!(SequenceCache::load(&dir, key ^ 1, 1).is_none());
        let path = cache_path(&dir, key);
        let mut bytes = std::fs::read(&path).unwrap();
        let n = bytes.len();
        bytes[n - 1] ^= 0xff;
        std::fs::write(&path, bytes).unwrap();
        assert!(SequenceCache::load(&dir, key, 1).is_none());
        std::fs::remove_dir_all(&dir).ok();
    }
}
