//! Checkpoints and resume. A checkpoint (`checkpoint-<n>.bin`) holds the
//! trainer's whole state: weights, heads, optimiser state, counters, the
//! long-term memory, the short-term memory and the last samples message taken
//! from each reid; it is written to a temporary file, synced and renamed, so
//! a file under the final name is complete. After checkpoint n the journal
//! `journal-<n>.log` records what changes until checkpoint n+1. The two newest
//! checkpoints and their journals are kept: if the newest is corrupt, the one
//! before it plus both journals rebuild the same memory.
//!
//! File: [`rpf_runtime::state_file`] with magic `RPFCKPT2`, bincode payload.

use std::path::{Path, PathBuf};

use rpf_runtime::state_file;

use crate::journal::{self, JournalRecord, JournalWriter};
use crate::online_trainer::{OnlineTrainer, TrainerState};

// 2: S and the samples chains are in the checkpoint (issue #17: acknowledged samples survive).
const MAGIC: &[u8; 8] = b"RPFCKPT2";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The file reads but its state does not fit this trainer.
    #[error("{path}")]
    State {
        path: String,
        #[source]
        source: crate::online_trainer::TrainerError,
    },
    #[error("the training thread panicked")]
    WorkerPanicked,
    #[error(transparent)]
    Journal(#[from] journal::JournalError),
    #[error(transparent)]
    StateFile(#[from] state_file::StateFileError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.display().to_string(), source }
}

fn state_err(path: &Path) -> impl FnOnce(crate::online_trainer::TrainerError) -> CheckpointError + '_ {
    move |source| CheckpointError::State { path: path.display().to_string(), source }
}

/// Writes `state` as checkpoint file `path` atomically.
pub fn write(path: &Path, state: &TrainerState) -> Result<(), CheckpointError> {
    let payload = state_file::encode(path, state)?;
    Ok(state_file::write(path, MAGIC, &payload)?)
}

/// Reads and verifies a checkpoint file.
pub fn read(path: &Path) -> Result<TrainerState, CheckpointError> {
    let payload = state_file::read(path, MAGIC, "an rpf trainer checkpoint")?;
    Ok(state_file::decode(path, &payload)?)
}

/// The trainer's state directory: checkpoints, journals, and where resume starts.
pub struct StateStore {
    dir: PathBuf,
    /// Number of the newest checkpoint written or resumed (0: none yet).
    seq: u64,
    journal: Option<JournalWriter>,
}

/// What resume found, for the log and `TrainerStatus`.
#[derive(Debug, Clone, Default)]
pub struct Resume {
    pub checkpoint: Option<u64>,
    pub journal_records: usize,
    pub warnings: Vec<String>,
    pub last_published: u64,
    pub last_steps: u64,
}

impl Resume {
    pub fn describe(&self) -> String {
        let base = match self.checkpoint {
            Some(n) => format!("checkpoint {n}"),
            None => "pretrained weights (no checkpoint)".to_string(),
        };
        let mut s = format!("{base} + journal ({} records)", self.journal_records);
        for w in &self.warnings {
            s.push_str("; ");
            s.push_str(w);
        }
        s
    }
}

fn numbered(dir: &Path, prefix: &str, suffix: &str) -> Vec<u64> {
    let mut out: Vec<u64> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.strip_prefix(prefix)?.strip_suffix(suffix)?.parse().ok())
        .collect();
    out.sort_unstable();
    out
}

impl StateStore {
    pub fn open(dir: &Path) -> Result<StateStore, CheckpointError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        Ok(StateStore { dir: dir.to_path_buf(), seq: 0, journal: None })
    }

    /// Deletes every checkpoint and journal in `dir` (nothing else).
    pub fn discard(dir: &Path) -> Result<(), CheckpointError> {
        for n in numbered(dir, "checkpoint-", ".bin") {
            let path = dir.join(format!("checkpoint-{n}.bin"));
            std::fs::remove_file(&path).map_err(io_err(&path))?;
        }
        for n in numbered(dir, "journal-", ".log") {
            let path = dir.join(format!("journal-{n}.log"));
            std::fs::remove_file(&path).map_err(io_err(&path))?;
        }
        Ok(())
    }

    pub fn checkpoint_path(&self, n: u64) -> PathBuf {
        self.dir.join(format!("checkpoint-{n}.bin"))
    }

    pub fn journal_path(&self, n: u64) -> PathBuf {
        self.dir.join(format!("journal-{n}.log"))
    }

    /// [`StateStore::recover`], then a fresh checkpoint so the next journal
    /// starts clean (a torn file is never appended to).
    pub fn resume(&mut self, trainer: &mut OnlineTrainer) -> Result<Resume, CheckpointError> {
        let resume = self.recover(trainer)?;
        self.checkpoint(trainer)?;
        Ok(resume)
    }

    /// Restores the newest valid checkpoint into `trainer` and replays the
    /// journals after it. Reads only: nothing in the directory changes.
    pub fn recover(&mut self, trainer: &mut OnlineTrainer) -> Result<Resume, CheckpointError> {
        let mut resume = Resume::default();
        let checkpoints = numbered(&self.dir, "checkpoint-", ".bin");
        let mut base = 0;
        for n in checkpoints.iter().rev() {
            let path = self.checkpoint_path(*n);
            match read(&path).and_then(|s| trainer.restore(&s).map_err(state_err(&path))) {
                Ok(()) => {
                    base = *n;
                    resume.checkpoint = Some(*n);
                    resume.last_published = trainer.version();
                    break;
                }
                Err(e) => {
                    let w = format!("skipped {}", rpf_runtime::ErrorChain(&e));
                    tracing::warn!("{w}; falling back to the checkpoint before it");
                    resume.warnings.push(w);
                }
            }
        }
        if resume.checkpoint.is_none() && !checkpoints.is_empty() {
            resume.warnings.push("no valid checkpoint: started from the pretrained weights".into());
        }
        for j in numbered(&self.dir, "journal-", ".log").into_iter().filter(|j| *j >= base) {
            let path = self.journal_path(j);
            let read = journal::read(&path)?;
            if read.torn_bytes > 0 {
                let w = format!("{}: ignored a torn tail of {} bytes after {} valid records", path.display(), read.torn_bytes, read.records.len());
                tracing::warn!("{w}");
                resume.warnings.push(w);
            }
            for r in &read.records {
                match r {
                    JournalRecord::Memory(op) => trainer.replay(op).map_err(state_err(&path))?,
                    JournalRecord::Published { version, steps } => {
                        resume.last_published = resume.last_published.max(*version);
                        resume.last_steps = resume.last_steps.max(*steps);
                    }
                    JournalRecord::Samples { producer, seq, samples } => trainer.replay_samples(*producer, *seq, samples),
                }
            }
            resume.journal_records += read.records.len();
        }
        trainer.ensure_version_above(resume.last_published);
        trainer.ensure_steps_at_least(resume.last_steps);
        self.seq = checkpoints.last().copied().unwrap_or(0).max(numbered(&self.dir, "journal-", ".log").last().copied().unwrap_or(0));
        Ok(resume)
    }

    /// Writes checkpoint n+1, starts journal n+1 and drops what is older than checkpoint n.
    pub fn checkpoint(&mut self, trainer: &mut OnlineTrainer) -> Result<(), CheckpointError> {
        let _span = tracing::info_span!("checkpoint", n = self.seq + 1).entered();
        // The old journal gets everything up to this checkpoint, so the one
        // before it plus both journals still rebuild L if this file is lost.
        self.journal(trainer, None)?;
        let _ = trainer.take_memory_log();
        self.flush()?;
        let n = self.seq + 1;
        write(&self.checkpoint_path(n), &trainer.state())?;
        self.journal = Some(JournalWriter::create(&self.journal_path(n))?);
        self.seq = n;
        for old in numbered(&self.dir, "checkpoint-", ".bin").into_iter().filter(|c| *c + 1 < n) {
            let _ = std::fs::remove_file(self.checkpoint_path(old));
        }
        for old in numbered(&self.dir, "journal-", ".log").into_iter().filter(|j| *j + 1 < n) {
            let _ = std::fs::remove_file(self.journal_path(old));
        }
        Ok(())
    }

    /// Appends L's changes since the last call (and a published version, if any).
    pub fn journal(&mut self, trainer: &mut OnlineTrainer, published: Option<u64>) -> Result<(), CheckpointError> {
        let Some(j) = self.journal.as_mut() else { return Ok(()) };
        for op in trainer.take_memory_log() {
            j.append(&JournalRecord::Memory(op))?;
        }
        if let Some(version) = published {
            j.append(&JournalRecord::Published { version, steps: trainer.steps() })?;
        }
        Ok(())
    }

    /// Appends a samples message the trainer just took (durable at the next [`StateStore::flush`]).
    pub fn journal_samples(&mut self, producer: u64, seq: u64, samples: &[std::sync::Arc<crate::sample::Sample>]) -> Result<(), CheckpointError> {
        let Some(j) = self.journal.as_mut() else { return Ok(()) };
        j.append(&JournalRecord::Samples { producer, seq, samples: samples.iter().map(|s| (**s).clone()).collect() })?;
        Ok(())
    }

    /// Writes and syncs the journal: everything appended so far is durable.
    pub fn flush(&mut self) -> Result<(), CheckpointError> {
        if let Some(j) = self.journal.as_mut() {
            j.flush()?;
        }
        Ok(())
    }

    pub fn since_flush(&self) -> std::time::Duration {
        self.journal.as_ref().map_or(std::time::Duration::ZERO, |j| j.since_flush())
    }

    pub fn seq(&self) -> u64 {
        self.seq
    }
}
