//! A service's state on disk as one file that is either complete or
//! recognisably broken: `MAGIC` (8 bytes) · u64 payload length · u64 xxh3 of
//! the payload · payload. Written to a temporary file, synced and renamed, so
//! a file under its final name is never half-written; read back only if the
//! magic, length and checksum all hold. The reid snapshot and the trainer
//! checkpoint use it, each with its own magic and bincode payload.

use std::io::Write;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum StateFileError {
    #[error("{path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The file is there but is not a whole state file of this kind.
    #[error("{path}: {reason}")]
    Invalid { path: String, reason: String },
    #[error("{path}: encoding the state")]
    Encode {
        path: String,
        #[source]
        source: bincode::error::EncodeError,
    },
    #[error("{path}: decoding the state")]
    Decode {
        path: String,
        #[source]
        source: bincode::error::DecodeError,
    },
}

impl StateFileError {
    /// An I/O error on `path` (also for a directory the state goes into).
    pub fn io(path: &Path, source: std::io::Error) -> StateFileError {
        StateFileError::Io { path: path.display().to_string(), source }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StateFileError + '_ {
    move |source| StateFileError::io(path, source)
}

fn invalid(path: &Path, reason: impl ToString) -> StateFileError {
    StateFileError::Invalid { path: path.display().to_string(), reason: reason.to_string() }
}

/// Writes `payload` under `magic` to `path` atomically.
pub fn write(path: &Path, magic: &[u8; 8], payload: &[u8]) -> Result<(), StateFileError> {
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(magic).map_err(io(&tmp))?;
    f.write_all(&(payload.len() as u64).to_le_bytes()).map_err(io(&tmp))?;
    f.write_all(&xxhash_rust::xxh3::xxh3_64(payload).to_le_bytes()).map_err(io(&tmp))?;
    f.write_all(payload).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))?;
    if let Some(dir) = path.parent() {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// The verified payload of `path`; `what` names the expected kind of file in errors.
pub fn read(path: &Path, magic: &[u8; 8], what: &str) -> Result<Vec<u8>, StateFileError> {
    let mut bytes = std::fs::read(path).map_err(io(path))?;
    if bytes.len() < 24 || &bytes[..8] != magic {
        return Err(invalid(path, format!("not {what} (bad magic or too short)")));
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
    let sum = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    let payload = bytes.split_off(24);
    if payload.len() != len {
        return Err(invalid(path, format!("truncated: {} of {len} payload bytes", payload.len())));
    }
    if xxhash_rust::xxh3::xxh3_64(&payload) != sum {
        return Err(invalid(path, "checksum mismatch"));
    }
    Ok(payload)
}

/// Decodes a bincode payload that must be used up exactly.
pub fn decode<T: serde::de::DeserializeOwned>(path: &Path, payload: &[u8]) -> Result<T, StateFileError> {
    let (v, used) = bincode::serde::decode_from_slice::<T, _>(payload, bincode::config::standard())
        .map_err(|source| StateFileError::Decode { path: path.display().to_string(), source })?;
    if used != payload.len() {
        return Err(invalid(path, "trailing bytes after the state"));
    }
    Ok(v)
}

/// Encodes with bincode, naming `path` if it fails.
pub fn encode<T: serde::Serialize>(path: &Path, value: &T) -> Result<Vec<u8>, StateFileError> {
    bincode::serde::encode_to_vec(value, bincode::config::standard()).map_err(|source| StateFileError::Encode { path: path.display().to_string(), source })
}
