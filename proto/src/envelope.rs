//! The envelope around every payload on the wire.
//!
//! ```text
//! offset size field
//!      0    4 magic  b"RPFW"
//!      4    2 schema version (u16 LE)  — bumped on any incompatible message change
//!      6    2 message kind   (u16 LE)  — see MessageKind
//!      8    8 producer instance id (u64 LE)
//!     16    8 seq            (u64 LE)  — per publisher, or the frame's seq
//!     24    8 capture time   (u64 LE, ns since Unix epoch)
//!     32    8 publish time   (u64 LE, ns since Unix epoch)
//!     40    8 checksum       (u64 LE, xxh3-64 of bytes 0..40 and 48..)
//!     48    … bincode 2 (standard config) of the message
//! ```
//! Decoding is strict: a short buffer, a wrong magic, an unknown version or
//! kind, a checksum that does not match (any corrupted byte), a kind other
//! than the one expected, a payload that does not decode, and trailing bytes
//! after the payload are all errors.

use serde::de::DeserializeOwned;
use serde::Serialize;

pub const MAGIC: [u8; 4] = *b"RPFW";
pub const SCHEMA_VERSION: u16 = 8;
pub const HEADER_LEN: usize = 48;
const CHECKSUM_AT: usize = 40;
/// Largest payload a decoder accepts (a guard against hostile length prefixes).
pub const MAX_PAYLOAD: usize = 256 << 20;

type Config = bincode::config::Configuration<bincode::config::LittleEndian, bincode::config::Varint, bincode::config::Limit<MAX_PAYLOAD>>;

fn config() -> Config {
    bincode::config::standard().with_limit::<MAX_PAYLOAD>()
}

/// The message type tag of the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[repr(u16)]
pub enum MessageKind {
    Frame = 1,
    Detections = 2,
    Tracks = 3,
    TargetState = 4,
    TrainingSamples = 5,
    ModelWeights = 6,
    TrainerStatus = 7,
    VelocityCommand = 8,
    ServiceStatus = 9,
    SamplesAck = 10,
}

impl MessageKind {
    pub const ALL: [MessageKind; 10] = [
        MessageKind::Frame,
        MessageKind::Detections,
        MessageKind::Tracks,
        MessageKind::TargetState,
        MessageKind::TrainingSamples,
        MessageKind::ModelWeights,
        MessageKind::TrainerStatus,
        MessageKind::VelocityCommand,
        MessageKind::ServiceStatus,
        MessageKind::SamplesAck,
    ];

    pub fn from_u16(v: u16) -> Option<MessageKind> {
        Self::ALL.into_iter().find(|k| *k as u16 == v)
    }

    pub fn name(self) -> &'static str {
        match self {
            MessageKind::Frame => "Frame",
            MessageKind::Detections => "Detections",
            MessageKind::Tracks => "Tracks",
            MessageKind::TargetState => "TargetState",
            MessageKind::TrainingSamples => "TrainingSamples",
            MessageKind::ModelWeights => "ModelWeights",
            MessageKind::TrainerStatus => "TrainerStatus",
            MessageKind::VelocityCommand => "VelocityCommand",
            MessageKind::ServiceStatus => "ServiceStatus",
            MessageKind::SamplesAck => "SamplesAck",
        }
    }
}

/// A message type that travels in an envelope.
pub trait Message: Serialize + DeserializeOwned + Send + Sync + 'static {
    const KIND: MessageKind;
}

/// The decoded envelope header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Header {
    pub version: u16,
    pub kind: MessageKind,
    pub producer: u64,
    pub seq: u64,
    pub capture_ns: u64,
    pub publish_ns: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("truncated: {len} bytes, the header alone is {HEADER_LEN}")]
    Truncated { len: usize },
    #[error("bad magic {found:02x?} (expected \"RPFW\")")]
    BadMagic { found: [u8; 4] },
    #[error("schema version {found}, this build speaks {SCHEMA_VERSION}")]
    UnsupportedVersion { found: u16 },
    #[error("unknown message kind {found}")]
    UnknownKind { found: u16 },
    #[error("checksum mismatch: header says {stated:016x}, contents give {computed:016x}")]
    ChecksumMismatch { stated: u64, computed: u64 },
    #[error("message kind {found:?} where {expected:?} was expected")]
    WrongKind { expected: MessageKind, found: MessageKind },
    #[error("payload of {kind:?} does not decode: {reason}")]
    Payload { kind: MessageKind, reason: String },
    #[error("{extra} trailing bytes after the {kind:?} payload")]
    TrailingBytes { kind: MessageKind, extra: usize },
}

#[derive(Debug, thiserror::Error)]
#[error("cannot encode {kind:?}: {reason}")]
pub struct EncodeError {
    pub kind: MessageKind,
    pub reason: String,
}

/// Encodes `msg` with a header stamped `publish_ns = now`.
pub fn encode<M: Message>(msg: &M, producer: u64, seq: u64, capture_ns: u64) -> Result<Vec<u8>, EncodeError> {
    encode_stamped(msg, producer, seq, capture_ns, crate::now_ns())
}

/// Encodes `msg` under a header given whole: a replayed message keeps the
/// producer, sequence number and times it was first published with, so its
/// envelope is byte for byte the original.
pub fn encode_as<M: Message>(msg: &M, header: &Header) -> Result<Vec<u8>, EncodeError> {
    if header.kind != M::KIND || header.version != SCHEMA_VERSION {
        return Err(EncodeError {
            kind: M::KIND,
            reason: format!("header is for {:?} at schema version {}, this is {:?} at {SCHEMA_VERSION}", header.kind, header.version, M::KIND),
        });
    }
    encode_stamped(msg, header.producer, header.seq, header.capture_ns, header.publish_ns)
}

fn encode_stamped<M: Message>(msg: &M, producer: u64, seq: u64, capture_ns: u64, publish_ns: u64) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(HEADER_LEN + 64);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.extend_from_slice(&(M::KIND as u16).to_le_bytes());
    out.extend_from_slice(&producer.to_le_bytes());
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&capture_ns.to_le_bytes());
    out.extend_from_slice(&publish_ns.to_le_bytes());
    out.extend_from_slice(&[0; 8]);
    bincode::serde::encode_into_std_write(msg, &mut out, config()).map_err(|e| EncodeError { kind: M::KIND, reason: e.to_string() })?;
    seal(&mut out);
    Ok(out)
}

fn checksum(bytes: &[u8]) -> u64 {
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    h.update(&bytes[..CHECKSUM_AT]);
    h.update(&bytes[HEADER_LEN..]);
    h.digest()
}

/// Writes the checksum of an assembled envelope into its header.
fn seal(bytes: &mut [u8]) {
    let sum = checksum(bytes);
    bytes[CHECKSUM_AT..HEADER_LEN].copy_from_slice(&sum.to_le_bytes());
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// Decodes and checks the header only (cheap: used by monitors to count and time messages).
pub fn decode_header(bytes: &[u8]) -> Result<Header, DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Truncated { len: bytes.len() });
    }
    let magic: [u8; 4] = bytes[0..4].try_into().expect("4 bytes");
    if magic != MAGIC {
        return Err(DecodeError::BadMagic { found: magic });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != SCHEMA_VERSION {
        return Err(DecodeError::UnsupportedVersion { found: version });
    }
    let raw_kind = u16::from_le_bytes([bytes[6], bytes[7]]);
    let kind = MessageKind::from_u16(raw_kind).ok_or(DecodeError::UnknownKind { found: raw_kind })?;
    let stated = u64_at(bytes, CHECKSUM_AT);
    let computed = checksum(bytes);
    if stated != computed {
        return Err(DecodeError::ChecksumMismatch { stated, computed });
    }
    Ok(Header { version, kind, producer: u64_at(bytes, 8), seq: u64_at(bytes, 16), capture_ns: u64_at(bytes, 24), publish_ns: u64_at(bytes, 32) })
}

/// Decodes a whole envelope of the expected message type.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<(Header, M), DecodeError> {
    let header = decode_header(bytes)?;
    if header.kind != M::KIND {
        return Err(DecodeError::WrongKind { expected: M::KIND, found: header.kind });
    }
    let payload = &bytes[HEADER_LEN..];
    let (msg, used): (M, usize) =
        bincode::serde::decode_from_slice(payload, config()).map_err(|e| DecodeError::Payload { kind: M::KIND, reason: e.to_string() })?;
    if used != payload.len() {
        return Err(DecodeError::TrailingBytes { kind: M::KIND, extra: payload.len() - used });
    }
    Ok((header, msg))
}

/// Decodes any envelope into JSON for display (`rpf monitor --echo`); byte
/// buffers are summarised as `"<N bytes>"` rather than printed.
pub fn decode_to_json(bytes: &[u8]) -> Result<(Header, serde_json::Value), DecodeError> {
    let (h, mut v) = crate::json_form::message_json(bytes)?;
    summarise_bytes(&mut v);
    Ok((h, v))
}

/// Replaces byte buffers (base64 text longer than 64 characters in the JSON
/// form) by their length. Display only: the JSON form itself keeps them.
pub fn summarise_bytes(v: &mut serde_json::Value) {
    use base64::Engine;
    match v {
        serde_json::Value::String(s) if s.len() > 64 && s.bytes().all(|c| c.is_ascii_alphanumeric() || matches!(c, b'+' | b'/' | b'=')) => {
            if let Ok(n) = base64::engine::general_purpose::STANDARD.decode(s.as_bytes()).map(|b| b.len()) {
                *v = serde_json::Value::String(format!("<{n} bytes>"));
            }
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(summarise_bytes),
        serde_json::Value::Object(map) => map.values_mut().for_each(summarise_bytes),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::*;
    use proptest::prelude::*;

    fn sample_frame() -> Frame {
        Frame { seq: 7, source_index: 7, source: "test".into(), width: 8, height: 4, encoding: PixelEncoding::Rgb8, data: (0..96).collect() }
    }

    fn sample_detections() -> Detections {
        Detections {
            frame_seq: 3,
            image_width: 640,
            image_height: 360,
            persons: vec![PersonDetection {
                bbox: BBox { x: 1.0, y: 2.0, w: 30.0, h: 80.0 },
                score: 0.9,
                keypoint_status: KeypointStatus::Computed,
                keypoints: vec![Keypoint { x: 3.0, y: 4.0, confidence: 0.5 }; 33],
                parts: BodyParts { visible: [true, true, false, false], ..Default::default() },
                orientation: Orientation::Back,
                orientation_confidence: 0.8,
                ..Default::default()
            }],
        }
    }

    #[test]
    fn round_trip_keeps_header_and_message() {
        let f = sample_frame();
        let bytes = encode(&f, 42, 7, 1234).unwrap();
        let (h, back) = decode::<Frame>(&bytes).unwrap();
        assert_eq!(back, f);
        assert_eq!((h.producer, h.seq, h.capture_ns, h.kind), (42, 7, 1234, MessageKind::Frame));
        assert!(h.publish_ns >= 1234);
        let d = sample_detections();
        let (_, back) = decode::<Detections>(&encode(&d, 1, 1, 1).unwrap()).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn rejects_each_kind_of_corruption() {
        let good = encode(&sample_frame(), 1, 2, 3).unwrap();
        assert!(matches!(decode::<Frame>(&good[..10]), Err(DecodeError::Truncated { len: 10 })));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert!(matches!(decode::<Frame>(&bad), Err(DecodeError::BadMagic { .. })));
        let mut bad = good.clone();
        bad[4..6].copy_from_slice(&99u16.to_le_bytes());
        assert_eq!(decode::<Frame>(&bad).unwrap_err(), DecodeError::UnsupportedVersion { found: 99 });
        let mut bad = good.clone();
        bad[6..8].copy_from_slice(&500u16.to_le_bytes());
        assert_eq!(decode::<Frame>(&bad).unwrap_err(), DecodeError::UnknownKind { found: 500 });
        let mut bad = good.clone();
        *bad.last_mut().unwrap() ^= 1;
        assert!(matches!(decode::<Frame>(&bad), Err(DecodeError::ChecksumMismatch { .. })));
        assert!(matches!(decode::<Tracks>(&good), Err(DecodeError::WrongKind { .. })));
        // A producer that seals extra or missing bytes: the checksum matches, the payload does not.
        let mut bad = good.clone();
        bad.push(0);
        seal(&mut bad);
        assert!(matches!(decode::<Frame>(&bad), Err(DecodeError::TrailingBytes { extra: 1, .. })));
        let mut bad = good[..good.len() - 1].to_vec();
        seal(&mut bad);
        assert!(matches!(decode::<Frame>(&bad), Err(DecodeError::Payload { .. })));
    }

    #[test]
    fn echo_json_summarises_pixel_data() {
        let bytes = encode(&sample_frame(), 1, 2, 3).unwrap();
        let (_, v) = decode_to_json(&bytes).unwrap();
        assert_eq!(v["width"], 8);
        assert_eq!(v["data"], serde_json::Value::String("<96 bytes>".into()));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = decode::<Frame>(&bytes);
            let _ = decode::<Detections>(&bytes);
            let _ = decode_to_json(&bytes);
        }

        #[test]
        fn random_bytes_behind_a_valid_header_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..512), kind in 1u16..=9) {
            let mut bytes = encode(&sample_frame(), 1, 1, 1).unwrap()[..HEADER_LEN].to_vec();
            bytes[6..8].copy_from_slice(&kind.to_le_bytes());
            bytes.extend_from_slice(&tail);
            // Resealed, so the payload decoders themselves see the random bytes.
            seal(&mut bytes);
            let _ = decode_to_json(&bytes);
        }

        /// Every changed byte, truncation or extension of a valid message is rejected.
        #[test]
        fn mutations_are_rejected(pos in any::<prop::sample::Index>(), flip in 1u8..=255, cut in any::<prop::sample::Index>(), extra in proptest::collection::vec(any::<u8>(), 1..8)) {
            let good = encode(&sample_detections(), 5, 6, 7).unwrap();
            let mut m = good.clone();
            m[pos.index(good.len())] ^= flip;
            prop_assert!(decode::<Detections>(&m).is_err());
            prop_assert!(decode::<Detections>(&good[..cut.index(good.len())]).is_err());
            let mut longer = good.clone();
            longer.extend_from_slice(&extra);
            prop_assert!(decode::<Detections>(&longer).is_err());
            // Resealed (a buggy producer), extra bytes are still caught by the strict decoder.
            seal(&mut longer);
            let is_trailing = matches!(decode::<Detections>(&longer), Err(DecodeError::TrailingBytes { .. }));
            prop_assert!(is_trailing);
        }
    }
}
