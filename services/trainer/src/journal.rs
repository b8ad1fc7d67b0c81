//! The journal: every samples message taken, every change of L and every
//! published weights version since the last checkpoint, append-only, in
//! [`rpf_runtime::record_log`]'s records, so a tail torn by a crash is
//! recognised and ignored; everything before it is replayed.
//!
//! Durability (issue #17): a flush writes the buffer and `fdatasync`s the file.
//! Samples are flushed as soon as they are taken, and only what a flush has
//! made durable is acknowledged to reid, so an acknowledged sample survives a
//! crash of the trainer or of its host. L's changes and versions are flushed
//! at least every `journal_flush_ms`: a crash loses at most that much of L's
//! bookkeeping, never a sample reid no longer holds.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::consolidation::MemoryOp;
use crate::sample::Sample;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum JournalRecord {
    Memory(MemoryOp),
    /// A weights version went out after `steps` training steps; a restart
    /// continues above both, even when it falls back to an older checkpoint.
    Published {
        version: u64,
        steps: u64,
    },
    /// A samples message taken from reid `producer` (its `seq`), as kept: the
    /// samples with the ids the trainer gave them. Replayed into S.
    Samples {
        producer: u64,
        seq: u64,
        samples: Vec<Sample>,
    },
}

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("journal {path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("journal {path}: encoding a record")]
    Encode {
        path: String,
        #[source]
        source: bincode::error::EncodeError,
    },
}

pub struct JournalWriter {
    path: PathBuf,
    out: BufWriter<File>,
    last_flush: Instant,
    pub records: u64,
}

impl JournalWriter {
    /// Creates (truncating) a new journal file.
    pub fn create(path: &Path) -> Result<JournalWriter, JournalError> {
        let io = |source| JournalError::Io { path: path.display().to_string(), source };
        let f = OpenOptions::new().create(true).write(true).truncate(true).open(path).map_err(io)?;
        Ok(JournalWriter { path: path.to_path_buf(), out: BufWriter::with_capacity(1 << 20, f), last_flush: Instant::now(), records: 0 })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn append(&mut self, record: &JournalRecord) -> Result<(), JournalError> {
        let bytes = rpf_runtime::record_log::encode(record).map_err(|source| JournalError::Encode { path: self.path.display().to_string(), source })?;
        self.out.write_all(&bytes).map_err(|source| JournalError::Io { path: self.path.display().to_string(), source })?;
        self.records += 1;
        Ok(())
    }

    /// Writes buffered records and syncs them to the disk (they survive the
    /// process being killed and the host losing power).
    pub fn flush(&mut self) -> Result<(), JournalError> {
        self.last_flush = Instant::now();
        let io = |source| JournalError::Io { path: self.path.display().to_string(), source };
        self.out.flush().map_err(io)?;
        self.out.get_ref().sync_data().map_err(io)
    }

    pub fn since_flush(&self) -> std::time::Duration {
        self.last_flush.elapsed()
    }
}

/// What reading a journal found: its valid records and the bytes of a torn tail.
pub type JournalRead = rpf_runtime::record_log::Decoded<JournalRecord>;

/// Reads every valid record; stops at the first torn or corrupt one.
pub fn read(path: &Path) -> Result<JournalRead, JournalError> {
    let mut bytes = Vec::new();
    File::open(path).and_then(|mut f| f.read_to_end(&mut bytes)).map_err(|source| JournalError::Io { path: path.display().to_string(), source })?;
    Ok(rpf_runtime::record_log::decode(&bytes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::consolidation::test_support::sample;
    use crate::sample::BufferKey;
    use rpf_proto::{Orientation, SampleLabel};

    #[test]
    fn a_torn_tail_is_ignored_and_reported() {
        let dir = std::env::temp_dir().join(format!("rpf-journal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("journal-0.log");
        let mut w = JournalWriter::create(&path).unwrap();
        for id in 0..5 {
            let op = MemoryOp::Push { buffer: BufferKey::OtherFront, sample: sample(id, SampleLabel::Other, Orientation::Front) };
            w.append(&JournalRecord::Memory(op)).unwrap();
        }
        w.append(&JournalRecord::Published { version: 3, steps: 9 }).unwrap();
        w.flush().unwrap();
        let whole = read(&path).unwrap();
        assert_eq!((whole.records.len(), whole.torn_bytes), (6, 0));
        let len = std::fs::metadata(&path).unwrap().len();
        // Cut into the last record, then flip a byte inside the fourth.
        let f = OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(len - 3).unwrap();
        let torn = read(&path).unwrap();
        assert_eq!(torn.records.len(), 5);
        assert!(torn.torn_bytes > 0);
        let mut bytes = std::fs::read(&path).unwrap();
        let fourth = (bytes.len() - torn.torn_bytes) * 3 / 5 + 20;
        bytes[fourth] ^= 0xff;
        std::fs::write(&path, &bytes).unwrap();
        let corrupt = read(&path).unwrap();
        assert!(corrupt.records.len() < 5 && corrupt.records.len() >= 2, "{}", corrupt.records.len());
        assert_eq!(corrupt.records[..], whole.records[..corrupt.records.len()]);
        std::fs::remove_dir_all(&dir).ok();
    }
}
