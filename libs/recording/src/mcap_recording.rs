//! The recording file: MCAP, JSON messages, JSON Schema per message kind.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use rpf_proto::json_form;
use rpf_proto::MessageKind;

/// The MCAP profile field: none of the well-known ones fits.
const PROFILE: &str = "rpf";
const LIBRARY: &str = concat!("rpf-recording ", env!("CARGO_PKG_VERSION"));

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: MCAP: {source}")]
    Mcap { path: PathBuf, source: mcap::McapError },
    #[error("{path}: message {index} on {topic}: {reason}")]
    Message { path: PathBuf, index: u64, topic: String, reason: String },
}

/// One recorded message, as it was published.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The zenoh key it was published on.
    pub key: String,
    /// When the recorder received it, ns since the Unix epoch.
    pub log_time_ns: u64,
    /// The rpf envelope, byte for byte.
    pub envelope: Vec<u8>,
}

/// Writes a recording. `finish` writes the summary; a writer dropped without it
/// still leaves a file whose messages a reader gets (MCAP readers recover a
/// file without summary), but call it.
pub struct RecordingWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<MessageKind, u16>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    messages: u64,
}

impl RecordingWriter {
    pub fn create(path: &Path) -> Result<RecordingWriter, RecordingError> {
        let io = |source| RecordingError::Io { path: path.to_path_buf(), source };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let mcap = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(LIBRARY)
            .compression(Some(mcap::Compression::Lz4))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| RecordingError::Mcap { path: path.to_path_buf(), source })?;
        Ok(RecordingWriter { path: path.to_path_buf(), mcap, schemas: HashMap::new(), channels: BTreeMap::new(), sequence: 0, messages: 0 })
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordingError {
        RecordingError::Mcap { path: self.path.clone(), source }
    }

    /// Writes one envelope received on `key`. An envelope that does not decode, or a
    /// message with no JSON form, is an error naming the key; the file stays valid.
    pub fn write(&mut self, key: &str, envelope: &[u8], log_time_ns: u64) -> Result<(), RecordingError> {
        let bad = |reason: String| RecordingError::Message { path: self.path.clone(), index: self.messages, topic: key.to_string(), reason };
        let header = rpf_proto::decode_header(envelope).map_err(|e| bad(e.to_string()))?;
        let json = json_form::to_json(envelope).map_err(|e| bad(e.to_string()))?;
        let channel = self.channel(key, header.kind)?;
        self.sequence = self.sequence.wrapping_add(1);
        let h = mcap::records::MessageHeader { channel_id: channel, sequence: self.sequence, log_time: log_time_ns, publish_time: header.publish_ns };
        self.mcap.write_to_known_channel(&h, json.as_bytes()).map_err(|e| self.mcap_err(e))?;
        self.messages += 1;
        Ok(())
    }

    fn channel(&mut self, key: &str, kind: MessageKind) -> Result<u16, RecordingError> {
        if let Some(id) = self.channels.get(key) {
            return Ok(*id);
        }
        let schema = match self.schemas.get(&kind) {
            Some(id) => *id,
            None => {
                let text = json_form::schema(kind).to_string();
                let id = self.mcap.add_schema(&json_form::schema_name(kind), "jsonschema", text.as_bytes()).map_err(|e| self.mcap_err(e))?;
                self.schemas.insert(kind, id);
                id
            }
        };
        let id = self.mcap.add_channel(schema, key, "json", &BTreeMap::new()).map_err(|e| self.mcap_err(e))?;
        self.channels.insert(key.to_string(), id);
        Ok(id)
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<u64, RecordingError> {
        self.mcap.finish().map_err(|e| self.mcap_err(e))?;
        Ok(self.messages)
    }
}

/// Reads a recording (the whole file in memory).
pub struct RecordingReader {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl RecordingReader {
    pub fn open(path: &Path) -> Result<RecordingReader, RecordingError> {
        let bytes = std::fs::read(path).map_err(|source| RecordingError::Io { path: path.to_path_buf(), source })?;
        Ok(RecordingReader { path: path.to_path_buf(), bytes })
    }

    /// Every message in file order (the order they arrived in), turned back into
    /// its envelope. A message that is not rpf's JSON form is an error naming
    /// its index and topic.
    pub fn messages(&self) -> Result<impl Iterator<Item = Result<Recorded, RecordingError>> + '_, RecordingError> {
        self.messages_on(|_| true)
    }

    /// The messages on the keys `wanted` takes, in file order; the others are skipped
    /// before their JSON is parsed (a pass over the camera frames need not decode the
    /// samples and weights, nor the other way round).
    pub fn messages_on<'a>(
        &'a self,
        wanted: impl Fn(&str) -> bool + 'a,
    ) -> Result<impl Iterator<Item = Result<Recorded, RecordingError>> + 'a, RecordingError> {
        let stream = mcap::MessageStream::new(&self.bytes).map_err(|source| RecordingError::Mcap { path: self.path.clone(), source })?;
        Ok(stream.zip(0u64..).filter(move |(m, _)| m.as_ref().map_or(true, |m| wanted(&m.channel.topic))).map(|(m, index)| {
            let m = m.map_err(|source| RecordingError::Mcap { path: self.path.clone(), source })?;
            let bad = |reason: String| RecordingError::Message { path: self.path.clone(), index, topic: m.channel.topic.clone(), reason };
            if m.channel.message_encoding != "json" {
                return Err(bad(format!("message encoding {:?}, rpf writes \"json\"", m.channel.message_encoding)));
            }
            let envelope = json_form::from_json(&m.data).map_err(|e| bad(e.to_string()))?;
            Ok(Recorded { key: m.channel.topic.clone(), log_time_ns: m.log_time, envelope })
        }))
    }

    /// Every message, or the first error.
    pub fn read_all(&self) -> Result<Vec<Recorded>, RecordingError> {
        self.messages()?.collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::{BBox, Frame, PixelEncoding, TargetState};

    #[test]
    fn a_recording_gives_back_every_envelope_in_order_and_is_valid_mcap_json() {
        let dir = std::env::temp_dir().join(format!("rpf-recording-unit-{}", std::process::id()));
        let path = dir.join("run.mcap");
        let frame = Frame { seq: 0, source_index: 0, source: "x".into(), width: 2, height: 1, encoding: PixelEncoding::Rgb8, data: vec![9; 6] };
        let target = TargetState { frame_seq: 0, bbox: Some(BBox { x: 1.5, y: 2.0, w: 3.0, h: 4.0 }), confidence: 0.7, ..Default::default() };
        let sent = vec![
            Recorded { key: "rpf/r/camera/frames".into(), log_time_ns: 10, envelope: rpf_proto::encode(&frame, 1, 0, 5).unwrap() },
            Recorded { key: "rpf/r/reid/target".into(), log_time_ns: 12, envelope: rpf_proto::encode(&target, 2, 0, 5).unwrap() },
            Recorded { key: "rpf/r/camera/frames".into(), log_time_ns: 11, envelope: rpf_proto::encode(&frame, 1, 1, 6).unwrap() },
        ];
        let mut w = RecordingWriter::create(&path).unwrap();
        for r in &sent {
            w.write(&r.key, &r.envelope, r.log_time_ns).unwrap();
        }
        let err = w.write("rpf/r/x/y", b"not an envelope", 13).unwrap_err();
        assert!(err.to_string().contains("rpf/r/x/y"), "{err}");
        assert_eq!(w.finish().unwrap(), 3);
        let reader = RecordingReader::open(&path).unwrap();
        assert_eq!(reader.read_all().unwrap(), sent);
        // What a tool without rpf sees: JSON messages on channels with a jsonschema schema.
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let topics: Vec<(&str, &str, &str)> =
            summary.channels.values().map(|c| (c.topic.as_str(), c.message_encoding.as_str(), c.schema.as_ref().map_or("", |s| s.encoding.as_str()))).collect();
        assert_eq!(topics.len(), 2);
        assert!(topics.iter().all(|(_, enc, schema)| *enc == "json" && *schema == "jsonschema"), "{topics:?}");
        let first = mcap::MessageStream::new(&bytes).unwrap().next().unwrap().unwrap();
        let v: serde_json::Value = serde_json::from_slice(&first.data).unwrap();
        assert_eq!(v["message"]["data"], "CQkJCQkJ");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_or_foreign_file_is_named() {
        let err = RecordingReader::open(Path::new("/nonexistent/run.mcap")).err().unwrap();
        assert!(err.to_string().contains("/nonexistent/run.mcap"), "{err}");
        let dir = std::env::temp_dir().join(format!("rpf-recording-foreign-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("not.mcap");
        std::fs::write(&path, b"plain text, not MCAP").unwrap();
        let err = RecordingReader::open(&path).unwrap().read_all().unwrap_err();
        assert!(err.to_string().contains("not.mcap"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
