//! An append-only file of records that a crash can tear but not corrupt
//! unnoticed: each record is `[u32 length][u64 xxh3 of the payload][payload:
//! bincode]`. Reading stops at the first record whose length, checksum or
//! decoding does not hold (a tail torn by a kill or a power loss); everything
//! before it is returned. The trainer's journal and reid's sample outbox use it.

use serde::de::DeserializeOwned;
use serde::Serialize;

const HEADER: usize = 12;

/// `record` framed for appending.
pub fn encode<T: Serialize>(record: &T) -> Result<Vec<u8>, bincode::error::EncodeError> {
    let payload = bincode::serde::encode_to_vec(record, bincode::config::standard())?;
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&xxhash_rust::xxh3::xxh3_64(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// What reading a log found.
#[derive(Debug)]
pub struct Decoded<T> {
    pub records: Vec<T>,
    /// Bytes after the last valid record (a torn tail), 0 when the log ends cleanly.
    pub torn_bytes: usize,
}

/// Every valid record of `bytes`, up to the first torn or corrupt one.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Decoded<T> {
    let mut records = Vec::new();
    let mut at = 0;
    while bytes.len() - at >= HEADER {
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        let sum = u64::from_le_bytes(bytes[at + 4..at + 12].try_into().expect("8 bytes"));
        let Some(payload) = bytes.get(at + HEADER..at + HEADER + len) else { break };
        if xxhash_rust::xxh3::xxh3_64(payload) != sum {
            break;
        }
        match bincode::serde::decode_from_slice::<T, _>(payload, bincode::config::standard()) {
            Ok((r, used)) if used == len => records.push(r),
            _ => break,
        }
        at += HEADER + len;
    }
    Decoded { records, torn_bytes: bytes.len() - at }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_a_torn_or_altered_tail_is_cut_off() {
        let mut log = Vec::new();
        for r in ["one", "two", "three"] {
            log.extend(encode(&r.to_string()).unwrap());
        }
        let whole: Decoded<String> = decode(&log);
        assert_eq!((whole.records, whole.torn_bytes), (vec!["one".to_string(), "two".into(), "three".into()], 0));
        // Torn inside the last record.
        let torn: Decoded<String> = decode(&log[..log.len() - 2]);
        assert_eq!(torn.records.len(), 2);
        assert!(torn.torn_bytes > 0);
        // A flipped byte in the second record's payload: only the first is trusted.
        let mut altered = log.clone();
        let second = encode(&"one".to_string()).unwrap().len() + HEADER;
        altered[second] ^= 0xff;
        let d: Decoded<String> = decode(&altered);
        assert_eq!(d.records, vec!["one".to_string()]);
        assert_eq!(d.torn_bytes, log.len() - second + HEADER);
    }
}
