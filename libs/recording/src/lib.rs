//! Recordings of a run: every rpf message of a robot, as published, in an
//! [MCAP](https://mcap.dev/spec) file, and their replay over zenoh.
//!
//! - [`mcap_recording`]: the file. One channel per zenoh key, one schema per
//!   message kind (`rpf.TargetState`, …, encoding `jsonschema`), messages in
//!   rpf's JSON form (`{"header": …, "message": …}`, `message_encoding`
//!   `json`; see `rpf_proto::json_form`), log time = arrival, publish time =
//!   the envelope's. Foxglove and the `mcap` CLI open it without rpf.
//! - [`recorder`]: a zenoh subscriber that writes what arrives (`rpf record`,
//!   `rpf demo --record`), off the zenoh callback thread.
//! - [`replay`]: publishes a recording again, at its recorded pace or as fast
//!   as the subscribers take it (`rpf replay`). A replayed envelope is the
//!   recorded one byte for byte.

pub mod mcap_recording;
pub mod recorder;
pub mod replay;

pub use mcap_recording::{Recorded, RecordingError, RecordingReader, RecordingWriter};
pub use recorder::{Recorder, RecorderReport};
pub use replay::{replay, Pace, ReplayError, ReplayOptions, ReplayReport};
