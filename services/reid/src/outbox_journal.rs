//! The sample outbox on disk (issue #17), so that a killed reid does not lose
//! what the trainer had not acknowledged yet: every message is journaled when
//! it is pushed, before it is sent, and every acknowledgement after it came.
//! A restarted reid that continues its session (its snapshot was restored)
//! takes the unacknowledged messages back, under the same producer id and
//! numbering, so the trainer tells what it already took (a duplicate, acked
//! again) from what it never got.
//!
//! File `outbox.log` in reid's state directory, in
//! [`rpf_runtime::record_log`]'s records: first [`OutboxRecord::Chain`], then
//! pushes and acknowledgements in order. Each record is written straight to the
//! file (no user-space buffer), so it survives the process being killed; it is
//! not synced per record (the frame path does not wait for a disk), so a crash
//! of the whole host may lose the last records. The log is rewritten with only
//! the unacknowledged messages whenever everything is acknowledged, and when it
//! has grown to twice what is unacknowledged (messages acknowledged, or dropped
//! beyond the outbox's bound while no trainer is reachable, stay in it until
//! then), so it stays bounded however long the trainer is away.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use rpf_proto::TrainingSamples;
use serde::{Deserialize, Serialize};

const FILE: &str = "outbox.log";
/// Below this the log is not rewritten for size alone.
const COMPACT_MIN_BYTES: u64 = 8 << 20;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum OutboxRecord {
    /// The producer id the trainer knows these messages by, and the number the
    /// next new message gets (what a rewrite has to carry over).
    Chain {
        producer: u64,
        next_seq: u64,
        acked: Option<u64>,
    },
    Pushed(TrainingSamples),
    Acked(u64),
}

#[derive(Debug, thiserror::Error)]
pub enum OutboxJournalError {
    #[error("sample outbox journal {path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("sample outbox journal {path}: encoding a record")]
    Encode {
        path: String,
        #[source]
        source: bincode::error::EncodeError,
    },
    /// The file reads but is not a journal this reid can continue.
    #[error("sample outbox journal {path}: {reason}")]
    Content { path: String, reason: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutboxJournalError + '_ {
    move |source| OutboxJournalError::Io { path: path.display().to_string(), source }
}

fn encode_err(path: &Path) -> impl FnOnce(bincode::error::EncodeError) -> OutboxJournalError + '_ {
    move |source| OutboxJournalError::Encode { path: path.display().to_string(), source }
}

/// What a journal held: the chain to continue.
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveredOutbox {
    pub producer: u64,
    /// Above every number the previous process gave out.
    pub next_seq: u64,
    pub acked: Option<u64>,
    /// Unacknowledged messages, oldest first.
    pub pending: Vec<TrainingSamples>,
    /// Bytes of a torn last record, ignored.
    pub torn_bytes: usize,
}

pub struct OutboxJournal {
    path: PathBuf,
    file: File,
    producer: u64,
    bytes: u64,
}

impl OutboxJournal {
    pub fn path_in(dir: &Path) -> PathBuf {
        dir.join(FILE)
    }

    /// Starts the journal of `dir` afresh with `producer`'s chain at `next_seq`
    /// and the messages `pending` (none for a new session).
    pub fn create(dir: &Path, producer: u64, next_seq: u64, acked: Option<u64>, pending: &[&TrainingSamples]) -> Result<OutboxJournal, OutboxJournalError> {
        let path = Self::path_in(dir);
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let mut bytes = rpf_runtime::record_log::encode(&OutboxRecord::Chain { producer, next_seq, acked }).map_err(encode_err(&path))?;
        for m in pending {
            bytes.extend(rpf_runtime::record_log::encode(&OutboxRecord::Pushed((*m).clone())).map_err(encode_err(&path))?);
        }
        // Written whole under another name and renamed: a kill mid-rewrite leaves the old log.
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, &bytes).map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io_err(&path))?;
        let file = OpenOptions::new().append(true).open(&path).map_err(io_err(&path))?;
        Ok(OutboxJournal { path, file, producer, bytes: bytes.len() as u64 })
    }

    /// The chain `dir`'s journal holds, if there is one that reads; `capacity`
    /// is the outbox's bound (older unacknowledged messages were dropped by it).
    pub fn recover(dir: &Path, capacity: usize) -> Result<Option<RecoveredOutbox>, OutboxJournalError> {
        let path = Self::path_in(dir);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_err(&path)(e)),
        };
        let log = rpf_runtime::record_log::decode::<OutboxRecord>(&bytes);
        let mut records = log.records.into_iter();
        let Some(OutboxRecord::Chain { producer, next_seq, acked }) = records.next() else {
            return Err(OutboxJournalError::Content { path: path.display().to_string(), reason: "does not start with its chain".into() });
        };
        let (mut next_seq, mut acked) = (next_seq, acked);
        let mut pending = std::collections::VecDeque::new();
        for r in records {
            match r {
                OutboxRecord::Pushed(m) => {
                    next_seq = next_seq.max(m.seq + 1);
                    pending.push_back(m);
                    if pending.len() > capacity.max(1) {
                        pending.pop_front();
                    }
                }
                OutboxRecord::Acked(seq) => {
                    acked = Some(acked.map_or(seq, |a| a.max(seq)));
                    pending.retain(|m: &TrainingSamples| m.seq > seq);
                }
                OutboxRecord::Chain { .. } => {}
            }
        }
        Ok(Some(RecoveredOutbox { producer, next_seq, acked, pending: pending.into(), torn_bytes: log.torn_bytes }))
    }

    fn append(&mut self, record: &OutboxRecord) -> Result<(), OutboxJournalError> {
        let bytes = rpf_runtime::record_log::encode(record).map_err(encode_err(&self.path))?;
        self.file.write_all(&bytes).map_err(io_err(&self.path))?;
        self.bytes += bytes.len() as u64;
        Ok(())
    }

    pub fn pushed(&mut self, msg: &TrainingSamples) -> Result<(), OutboxJournalError> {
        self.append(&OutboxRecord::Pushed(msg.clone()))
    }

    /// The trainer has every message up to `seq`.
    pub fn acked(&mut self, seq: u64) -> Result<(), OutboxJournalError> {
        self.append(&OutboxRecord::Acked(seq))
    }

    /// Rewrites the log as the chain at `next_seq` / `acked` with only `pending`
    /// (the unacknowledged messages) when that is nothing, or much less than the log.
    pub fn compact_if_due(&mut self, next_seq: u64, acked: Option<u64>, pending: &[&TrainingSamples]) -> Result<(), OutboxJournalError> {
        let pending_bytes: u64 = pending.iter().map(|m| m.samples.iter().map(|s| s.patch.rgb.len() as u64).sum::<u64>()).sum();
        if pending.is_empty() || (self.bytes > COMPACT_MIN_BYTES && self.bytes > 2 * pending_bytes) {
            let dir = self.path.parent().map(Path::to_path_buf).unwrap_or_default();
            *self = Self::create(&dir, self.producer, next_seq, acked, pending)?;
        }
        Ok(())
    }

    /// Size of the log file, bytes.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(seq: u64) -> TrainingSamples {
        TrainingSamples { frame_seq: seq * 10, seq, ..Default::default() }
    }

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rpf-outbox-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn what_was_pushed_and_not_acknowledged_is_recovered_with_its_chain() {
        let dir = temp("recover");
        assert_eq!(OutboxJournal::recover(&dir, 8).unwrap(), None, "no journal: a new chain");
        let mut j = OutboxJournal::create(&dir, 0xabc, 1, None, &[]).unwrap();
        for s in 1..=4 {
            j.pushed(&msg(s)).unwrap();
        }
        j.acked(2).unwrap();
        j.compact_if_due(5, Some(2), &[&msg(3), &msg(4)]).unwrap();
        j.pushed(&msg(5)).unwrap();
        // Killed here: nothing closed, nothing flushed beyond the writes.
        drop(j);
        let r = OutboxJournal::recover(&dir, 8).unwrap().unwrap();
        assert_eq!((r.producer, r.next_seq, r.acked, r.torn_bytes), (0xabc, 6, Some(2), 0));
        assert_eq!(r.pending.iter().map(|m| m.seq).collect::<Vec<_>>(), [3, 4, 5]);
        // Only the newest `capacity` are kept, as the outbox would have.
        let r = OutboxJournal::recover(&dir, 2).unwrap().unwrap();
        assert_eq!(r.pending.iter().map(|m| m.seq).collect::<Vec<_>>(), [4, 5]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn everything_acknowledged_rewrites_the_log_and_a_torn_tail_is_ignored() {
        let dir = temp("compact");
        let mut j = OutboxJournal::create(&dir, 7, 1, None, &[]).unwrap();
        j.pushed(&msg(1)).unwrap();
        j.pushed(&msg(2)).unwrap();
        let before = j.bytes();
        j.acked(2).unwrap();
        j.compact_if_due(3, Some(2), &[]).unwrap();
        assert!(j.bytes() < before, "rewritten with nothing pending: {} ≥ {before}", j.bytes());
        j.pushed(&msg(3)).unwrap();
        let r = OutboxJournal::recover(&dir, 8).unwrap().unwrap();
        assert_eq!((r.next_seq, r.acked, r.pending.len()), (4, Some(2), 1));
        // A kill mid-write: the torn record is left out, the rest stands.
        let path = OutboxJournal::path_in(&dir);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend(rpf_runtime::record_log::encode(&OutboxRecord::Pushed(msg(4))).unwrap());
        bytes.truncate(bytes.len() - 3);
        std::fs::write(&path, &bytes).unwrap();
        let r = OutboxJournal::recover(&dir, 8).unwrap().unwrap();
        assert_eq!(r.pending.iter().map(|m| m.seq).collect::<Vec<_>>(), [3]);
        assert!(r.torn_bytes > 0);
        // Not a journal at all: an error naming the file, not a silent new chain.
        std::fs::write(&path, b"garbage").unwrap();
        let e = OutboxJournal::recover(&dir, 8).unwrap_err();
        assert!(e.to_string().contains("outbox.log"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
