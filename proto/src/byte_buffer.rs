//! How byte buffers (pixels, patches, tensors) are serialized: raw bytes on
//! the wire (bincode; the same bytes `serde_bytes` writes), base64 text in
//! human-readable formats (JSON: `rpf monitor --echo`, recordings), the
//! encoding JSON Schema and Foxglove expect for `"contentEncoding": "base64"`.

use base64::Engine;
use serde::{Deserialize, Deserializer, Serializer};

const BASE64: base64::engine::GeneralPurpose = base64::engine::general_purpose::STANDARD;

pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
    if s.is_human_readable() {
        s.serialize_str(&BASE64.encode(bytes))
    } else {
        s.serialize_bytes(bytes)
    }
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
    if d.is_human_readable() {
        let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        BASE64.decode(text.as_bytes()).map_err(|e| serde::de::Error::custom(format!("byte buffer is not base64: {e}")))
    } else {
        serde_bytes::deserialize(d)
    }
}

#[cfg(test)]
mod tests {
    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct WithBytes {
        #[serde(with = "super")]
        data: Vec<u8>,
    }

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct WithSerdeBytes {
        #[serde(with = "serde_bytes")]
        data: Vec<u8>,
    }

    #[test]
    fn the_wire_bytes_are_those_of_serde_bytes_and_json_is_base64() {
        let data: Vec<u8> = (0..=255).collect();
        let cfg = bincode::config::standard();
        let ours = bincode::serde::encode_to_vec(WithBytes { data: data.clone() }, cfg).unwrap();
        let theirs = bincode::serde::encode_to_vec(WithSerdeBytes { data: data.clone() }, cfg).unwrap();
        assert_eq!(ours, theirs);
        let (back, _): (WithBytes, usize) = bincode::serde::decode_from_slice(&ours, cfg).unwrap();
        assert_eq!(back.data, data);
        let json = serde_json::to_string(&WithBytes { data: vec![1, 2, 3] }).unwrap();
        assert_eq!(json, r#"{"data":"AQID"}"#);
        assert_eq!(serde_json::from_str::<WithBytes>(&json).unwrap().data, vec![1, 2, 3]);
        let err = serde_json::from_str::<WithBytes>(r#"{"data":"not base64!"}"#).unwrap_err();
        assert!(err.to_string().contains("not base64"), "{err}");
    }
}
