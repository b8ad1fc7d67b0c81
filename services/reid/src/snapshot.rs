//! The reid service's state on disk, so a restarted reid goes on following the
//! same person: the trainer weights in use, the short-term memory (patches and
//! their features), and the lifecycle (target id, state, counters). The
//! classifiers are refit from the memory on restore, so they are not stored.
//!
//! Written periodically while running (off the frame path, by
//! [`SnapshotWriter`]) and once more on shutdown. A file under its final name
//! is complete (temporary file, sync, rename); the previous snapshot is kept as
//! `snapshot.prev.bin`, and a corrupt newest one falls back to it.
//!
//! File: [`rpf_runtime::state_file`] with magic `RPFREID3`, bincode payload.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rpf_proto::ModelWeights;
use rpf_runtime::state_file;
use serde::{Deserialize, Serialize};

use crate::lifecycle::LifecycleSnapshot;
use crate::short_term_memory::MemorySample;

// 2: weights carry their signer and signature (wire schema 7).
// 3: the ids the pretrained anchor holds contradicted.
const MAGIC: &[u8; 8] = b"RPFREID3";
const CURRENT: &str = "snapshot.bin";
const PREVIOUS: &str = "snapshot.prev.bin";

#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    #[error("reid snapshot {path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("reid snapshot")]
    StateFile(#[from] state_file::StateFileError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SnapshotError + '_ {
    move |source| SnapshotError::Io { path: path.display().to_string(), source }
}

/// Everything a restarted reid needs to continue.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReidSnapshot {
    /// When it was taken (ms since the Unix epoch): an old snapshot is a different session.
    pub saved_unix_ms: u64,
    /// Robot name it belongs to.
    pub robot: String,
    /// The trainer weights in use (none: the pretrained weights).
    pub weights: Option<ModelWeights>,
    pub memory: Vec<MemorySample>,
    pub lifecycle: LifecycleSnapshot,
    /// Track ids the pretrained anchor found less like the target than another
    /// track and has not cleared (`anchor::Anchor::judge`).
    pub anchor_contradicted: Vec<u64>,
    pub next_sample_id: u64,
    /// The last frame it answered.
    pub frame_seq: u64,
}

impl ReidSnapshot {
    pub fn age(&self) -> Duration {
        Duration::from_millis(unix_ms().saturating_sub(self.saved_unix_ms))
    }
}

pub fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

/// Writes `snapshot` into `dir` atomically, keeping the previous one.
pub fn write(dir: &Path, snapshot: &ReidSnapshot) -> Result<(), SnapshotError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let current = dir.join(CURRENT);
    let payload = state_file::encode(&current, snapshot)?;
    if current.exists() {
        std::fs::rename(&current, dir.join(PREVIOUS)).map_err(io_err(&current))?;
    }
    Ok(state_file::write(&current, MAGIC, &payload)?)
}

/// Reads and verifies one snapshot file.
pub fn read(path: &Path) -> Result<ReidSnapshot, SnapshotError> {
    let payload = state_file::read(path, MAGIC, "an rpf reid snapshot")?;
    Ok(state_file::decode(path, &payload)?)
}

/// The newest readable snapshot in `dir`: the current one, else the previous
/// one (a corrupt file is logged and skipped); `None` when neither is there.
pub fn load(dir: &Path) -> Option<(PathBuf, ReidSnapshot)> {
    for name in [CURRENT, PREVIOUS] {
        let path = dir.join(name);
        if !path.exists() {
            continue;
        }
        match read(&path) {
            Ok(s) => return Some((path, s)),
            Err(e) => tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "skipping a reid snapshot that does not read"),
        }
    }
    None
}

/// Deletes the snapshots in `dir` (a fresh start).
pub fn discard(dir: &Path) -> Result<(), SnapshotError> {
    for name in [CURRENT, PREVIOUS] {
        let path = dir.join(name);
        if path.exists() {
            std::fs::remove_file(&path).map_err(io_err(&path))?;
        }
    }
    Ok(())
}

/// Writes snapshots on a thread of its own, so encoding and syncing ~6 MB of
/// patches never delays a frame. At most one waits; a newer one replaces it.
pub struct SnapshotWriter {
    tx: Option<mpsc::SyncSender<ReidSnapshot>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl SnapshotWriter {
    pub fn spawn(dir: PathBuf) -> SnapshotWriter {
        let (tx, rx) = mpsc::sync_channel::<ReidSnapshot>(1);
        let handle = std::thread::Builder::new()
            .name("rpf-reid-snapshot".into())
            .spawn(move || {
                while let Ok(s) = rx.recv() {
                    if let Err(e) = write(&dir, &s) {
                        tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "could not write the reid snapshot");
                    }
                }
            })
            .expect("spawning the snapshot writer");
        SnapshotWriter { tx: Some(tx), handle: Some(handle) }
    }

    /// Hands a snapshot over; false when the previous one is still being written (this one is skipped).
    pub fn offer(&self, s: ReidSnapshot) -> bool {
        self.tx.as_ref().is_some_and(|tx| tx.try_send(s).is_ok())
    }

    /// Writes `last` after everything offered, and waits for it.
    pub fn finish(mut self, last: ReidSnapshot) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(last);
        }
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap(seq: u64) -> ReidSnapshot {
        ReidSnapshot {
            saved_unix_ms: unix_ms(),
            robot: "bot".into(),
            weights: None,
            memory: vec![],
            lifecycle: LifecycleSnapshot { state: rpf_proto::LifecycleState::Tracking, target: Some(3), training_frames: 10, absent: None, streaks: vec![] },
            anchor_contradicted: vec![4],
            next_sample_id: 7,
            frame_seq: seq,
        }
    }

    #[test]
    fn a_corrupt_newest_snapshot_falls_back_to_the_previous_one() {
        let dir = std::env::temp_dir().join(format!("rpf-reid-snap-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(load(&dir).is_none());
        write(&dir, &snap(1)).unwrap();
        write(&dir, &snap(2)).unwrap();
        assert_eq!(load(&dir).unwrap().1.frame_seq, 2);
        // Flip a payload byte of the newest: the checksum catches it.
        let cur = dir.join(CURRENT);
        let mut b = std::fs::read(&cur).unwrap();
        let n = b.len() - 1;
        b[n] ^= 0xff;
        std::fs::write(&cur, &b).unwrap();
        let err = rpf_runtime::ErrorChain(&read(&cur).unwrap_err()).to_string();
        assert!(err.contains("snapshot.bin") && err.contains("checksum"), "{err}");
        let (path, s) = load(&dir).unwrap();
        assert_eq!((s.frame_seq, path.file_name().unwrap().to_str().unwrap()), (1, PREVIOUS));
        discard(&dir).unwrap();
        assert!(load(&dir).is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
