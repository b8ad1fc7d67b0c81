//! The single owner of rpf's wire format.
//!
//! - [`messages`]: the serde structs of the data path (camera → … → follower).
//! - [`keys`]: key expressions `rpf/<robot>/<service>/<topic>` and liveliness keys.
//! - [`envelope`]: the versioned header around every bincode payload, strict decoding.
//! - [`topics`]: each topic's key, message type and quality of service.
//! - [`session`]: opening a zenoh session from a JSON5 file plus CLI overrides.
//! - [`weights_signature`]: the trainer's Ed25519 signature on its weights, checked by reid.
//! - [`named_enum`]: closed sets of config values, each name written once ([`named_enum!`]).
//! - [`pubsub`]: typed publishers and subscribers that apply the topic's QoS and
//!   count what they send, receive and reject.

pub mod byte_buffer;
pub mod envelope;
pub mod json_form;
pub mod keys;
pub mod messages;
pub mod named_enum;
pub mod pubsub;
pub mod session;
pub mod stats;
pub mod topics;
pub mod weights_signature;

pub use envelope::{decode, decode_header, encode, DecodeError, Header, Message, MessageKind};
pub use keys::{KeyError, Keys};
pub use messages::*;
pub use topics::{Qos, Topic};

/// Nanoseconds since the Unix epoch: the clock every header's times use.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// A random 64-bit id for one run of one service: a restart is a new instance.
pub fn new_instance_id() -> u64 {
    rand::random::<u64>() | 1
}
