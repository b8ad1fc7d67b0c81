//! The JSON form of an envelope: `{"header": …, "message": …}`, with a JSON
//! Schema per message kind. This is what a recording stores (`rpf record`,
//! MCAP with `json` messages and `jsonschema` schemas), so Foxglove or any
//! JSON tool reads it without rpf, and what `rpf replay` turns back into the
//! exact envelope that was published.
//!
//! Byte buffers are base64 (`crate::byte_buffer`). Numbers keep their value:
//! serde_json writes the shortest text that parses back to the same f32/f64.
//! A non-finite float has no JSON form; such a message is refused with an
//! error rather than written as `null` and lost on the way back.

use serde_json::Value;

use crate::envelope::{self, DecodeError, Header, Message, MessageKind};
use crate::messages::*;

#[derive(Debug, thiserror::Error)]
pub enum JsonFormError {
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error("{kind:?} has no JSON form: {reason}")]
    ToJson { kind: MessageKind, reason: String },
    #[error("not an rpf message in JSON form: {0}")]
    Shape(String),
    #[error("JSON of {kind:?} does not decode: {reason}")]
    FromJson { kind: MessageKind, reason: String },
    #[error(transparent)]
    Encode(#[from] envelope::EncodeError),
}

/// Calls `$f::<Type>` for the message type of `$kind`.
macro_rules! with_kind {
    ($kind:expr, $f:ident $(, $arg:expr)*) => {
        match $kind {
            MessageKind::Frame => $f::<Frame>($($arg),*),
            MessageKind::Detections => $f::<Detections>($($arg),*),
            MessageKind::Tracks => $f::<Tracks>($($arg),*),
            MessageKind::TargetState => $f::<TargetState>($($arg),*),
            MessageKind::TrainingSamples => $f::<TrainingSamples>($($arg),*),
            MessageKind::ModelWeights => $f::<ModelWeights>($($arg),*),
            MessageKind::TrainerStatus => $f::<TrainerStatus>($($arg),*),
            MessageKind::VelocityCommand => $f::<VelocityCommand>($($arg),*),
            MessageKind::ServiceStatus => $f::<ServiceStatus>($($arg),*),
            MessageKind::SamplesAck => $f::<SamplesAck>($($arg),*),
        }
    };
}

fn message_of<M: Message>(bytes: &[u8]) -> Result<(Header, Value), DecodeError> {
    let (h, m) = envelope::decode::<M>(bytes)?;
    let v = serde_json::to_value(&m).map_err(|e| DecodeError::Payload { kind: M::KIND, reason: e.to_string() })?;
    Ok((h, v))
}

/// The header and the message of an envelope, the message as JSON (byte buffers in base64).
pub fn message_json(bytes: &[u8]) -> Result<(Header, Value), DecodeError> {
    with_kind!(envelope::decode_header(bytes)?.kind, message_of, bytes)
}

/// `{"header": …, "message": …}` of an envelope, as text.
pub fn to_json(bytes: &[u8]) -> Result<String, JsonFormError> {
    let (header, message) = message_json(bytes)?;
    check_finite(&message, header.kind)?;
    let v = serde_json::json!({ "header": header, "message": message });
    serde_json::to_string(&v).map_err(|e| JsonFormError::ToJson { kind: header.kind, reason: e.to_string() })
}

/// serde_json turns NaN and ±∞ into `null`, which would not decode back.
fn check_finite(v: &Value, kind: MessageKind) -> Result<(), JsonFormError> {
    fn has_null(v: &Value) -> bool {
        match v {
            Value::Null => true,
            Value::Array(a) => a.iter().any(has_null),
            Value::Object(o) => o.values().any(has_null),
            _ => false,
        }
    }
    // Options are null as well; only a null the message type cannot take back is an error,
    // which the round trip decides.
    if has_null(v) {
        with_kind!(kind, parses_back, v, kind)?;
    }
    Ok(())
}

fn parses_back<M: Message>(v: &Value, kind: MessageKind) -> Result<(), JsonFormError> {
    serde_json::from_value::<M>(v.clone())
        .map(|_| ())
        .map_err(|e| JsonFormError::ToJson { kind, reason: format!("a value has no JSON form (NaN or infinity?): {e}") })
}

fn envelope_of<M: Message>(header: &Header, message: Value) -> Result<Vec<u8>, JsonFormError> {
    let m: M = serde_json::from_value(message).map_err(|e| JsonFormError::FromJson { kind: M::KIND, reason: e.to_string() })?;
    Ok(envelope::encode_as(&m, header)?)
}

/// The envelope that a JSON form came from, byte for byte (header included).
pub fn from_json(text: &[u8]) -> Result<Vec<u8>, JsonFormError> {
    let mut v: Value = serde_json::from_slice(text).map_err(|e| JsonFormError::Shape(e.to_string()))?;
    let header = v.get_mut("header").map(Value::take).ok_or_else(|| JsonFormError::Shape("no \"header\"".into()))?;
    let message = v.get_mut("message").map(Value::take).ok_or_else(|| JsonFormError::Shape("no \"message\"".into()))?;
    let header: Header = serde_json::from_value(header).map_err(|e| JsonFormError::Shape(format!("header: {e}")))?;
    with_kind!(header.kind, envelope_of, &header, message)
}

fn schema_of<M: Message + schemars::JsonSchema>() -> Value {
    let mut s = schemars::schema_for!(EnvelopeJson<M>).to_value();
    if let Some(o) = s.as_object_mut() {
        o.insert("title".into(), Value::String(schema_name(M::KIND)));
    }
    s
}

/// The JSON form's shape, for the schema only.
#[derive(schemars::JsonSchema)]
#[allow(dead_code, reason = "only its JSON Schema is used")]
struct EnvelopeJson<M> {
    header: Header,
    message: M,
}

/// The JSON Schema (draft 2020-12) of the JSON form of one message kind.
pub fn schema(kind: MessageKind) -> Value {
    with_kind!(kind, schema_of)
}

/// The schema's name in a recording, e.g. `rpf.TargetState`.
pub fn schema_name(kind: MessageKind) -> String {
    format!("rpf.{}", kind.name())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame {
        Frame { seq: 3, source_index: 3, source: "demo.mp4".into(), width: 2, height: 1, encoding: PixelEncoding::Rgb8, data: vec![0, 127, 255, 1, 2, 3] }
    }

    #[test]
    fn the_json_form_gives_back_the_same_envelope_byte_for_byte() {
        let f = encode_frame();
        let text = to_json(&f).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["header"]["kind"], "Frame");
        assert_eq!(v["message"]["data"], "AH//AQID");
        assert_eq!(from_json(text.as_bytes()).unwrap(), f);
        let t = TargetState { frame_seq: 9, confidence: 0.123_456_79, bbox: Some(BBox { x: 1.1, y: 2.2, w: 3.3, h: 1e-7 }), ..Default::default() };
        let bytes = envelope::encode(&t, 5, 9, 1_700_000_000_123_456_789).unwrap();
        assert_eq!(from_json(to_json(&bytes).unwrap().as_bytes()).unwrap(), bytes);
        // f64 too: serde_json's `float_roundtrip` parses back the very number written.
        for x in [0.1 + 0.2, 1.0 / 3.0, 123.456_789_012_345_67, f64::MIN_POSITIVE, 5e-324] {
            let st = ServiceStatus {
                service: "reid".into(),
                instance: 1,
                pid: 2,
                host: "h".into(),
                uptime_s: x,
                topics: vec![],
                processing_ms_p50: x * 7.0,
                processing_ms_p99: x / 3.0,
                processed: 3,
            };
            let bytes = envelope::encode(&st, 1, 1, 1).unwrap();
            assert_eq!(from_json(to_json(&bytes).unwrap().as_bytes()).unwrap(), bytes, "{x}");
        }
    }

    fn encode_frame() -> Vec<u8> {
        envelope::encode(&frame(), u64::MAX - 1, 3, 17).unwrap()
    }

    #[test]
    fn a_nan_has_no_json_form_and_says_so() {
        let t = TargetState { confidence: f32::NAN, ..Default::default() };
        let bytes = envelope::encode(&t, 1, 1, 1).unwrap();
        let err = to_json(&bytes).unwrap_err();
        assert!(err.to_string().contains("TargetState"), "{err}");
    }

    #[test]
    fn every_kind_has_a_schema_that_marks_byte_buffers_base64() {
        for kind in MessageKind::ALL {
            let s = schema(kind);
            assert_eq!(s["title"], schema_name(kind));
            assert!(s["properties"]["header"].is_object() && s["properties"]["message"].is_object(), "{kind:?}: {s}");
        }
        let text = schema(MessageKind::Frame).to_string();
        assert!(text.contains("\"contentEncoding\":\"base64\""), "{text}");
    }
}
