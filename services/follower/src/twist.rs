//! The command as a ROS 2 `geometry_msgs/msg/Twist` or
//! `geometry_msgs/msg/TwistStamped`, CDR-encoded the way ROS 2 serializes
//! them (classic CDR, little endian, with the 4-byte encapsulation header;
//! primitives aligned to their size from the end of that header):
//!
//! - `Twist`: `linear {x y z}`, `angular {x y z}`, six f64 (52 bytes);
//! - `TwistStamped`: `header {stamp {int32 sec, uint32 nanosec}, string
//!   frame_id}` then the `Twist`. A CDR string is its length with the NUL
//!   (u32), its bytes and the NUL; the f64s after it start at the next
//!   multiple of 8.
//!
//! Which key it travels on (a zenoh–DDS bridge or rmw_zenoh) is
//! [`crate::ros2`]'s business.

use rpf_proto::VelocityCommand;
use serde::{Deserialize, Serialize};

/// CDR little-endian encapsulation: representation id 0x0001, options 0.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Which ROS 2 message the command is sent as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ros2Message {
    /// `geometry_msgs/msg/Twist`.
    #[default]
    Twist,
    /// `geometry_msgs/msg/TwistStamped`: what ROS 2 Jazzy's diff_drive_controller takes by default.
    TwistStamped,
}

/// A `TwistStamped` header: the capture time of the frame the command answers, and the frame it is expressed in.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// ns since the Unix epoch.
    pub stamp_ns: u64,
    pub frame_id: String,
}

fn push_twist(out: &mut Vec<u8>, cmd: &VelocityCommand) {
    for v in [cmd.linear_x as f64, 0.0, 0.0, 0.0, 0.0, cmd.angular_z as f64] {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

pub fn encode_twist(cmd: &VelocityCommand) -> Vec<u8> {
    let mut out = Vec::with_capacity(52);
    out.extend_from_slice(&CDR_LE);
    push_twist(&mut out, cmd);
    out
}

pub fn encode_twist_stamped(cmd: &VelocityCommand, header: &Header) -> Vec<u8> {
    let mut out = Vec::with_capacity(72 + header.frame_id.len());
    out.extend_from_slice(&CDR_LE);
    // builtin_interfaces/Time: int32 sec (it wraps in 2038, as in ROS 2), uint32 nanosec.
    let sec = (header.stamp_ns / 1_000_000_000) as i32;
    let nanosec = (header.stamp_ns % 1_000_000_000) as u32;
    out.extend_from_slice(&sec.to_le_bytes());
    out.extend_from_slice(&nanosec.to_le_bytes());
    out.extend_from_slice(&(header.frame_id.len() as u32 + 1).to_le_bytes());
    out.extend_from_slice(header.frame_id.as_bytes());
    out.push(0);
    while !(out.len() - CDR_LE.len()).is_multiple_of(8) {
        out.push(0);
    }
    push_twist(&mut out, cmd);
    out
}

/// The command in the chosen message.
pub fn encode(message: Ros2Message, cmd: &VelocityCommand, header: &Header) -> Vec<u8> {
    match message {
        Ros2Message::Twist => encode_twist(cmd),
        Ros2Message::TwistStamped => encode_twist_stamped(cmd, header),
    }
}

/// A decoded `Twist` (for tests and monitors): linear then angular.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twist {
    pub linear: [f64; 3],
    pub angular: [f64; 3],
}

fn read_twist(body: &[u8]) -> Option<Twist> {
    if body.len() != 48 {
        return None;
    }
    let f = |i: usize| f64::from_le_bytes(body[8 * i..8 * i + 8].try_into().expect("8 bytes"));
    Some(Twist { linear: [f(0), f(1), f(2)], angular: [f(3), f(4), f(5)] })
}

/// (linear x, angular z) back from a CDR `Twist`.
pub fn decode_twist(bytes: &[u8]) -> Option<(f64, f64)> {
    let t = decode_twist_full(bytes)?;
    Some((t.linear[0], t.angular[2]))
}

/// Every field of a CDR `Twist`.
pub fn decode_twist_full(bytes: &[u8]) -> Option<Twist> {
    if bytes.len() < 4 || bytes[..4] != CDR_LE {
        return None;
    }
    read_twist(&bytes[4..])
}

/// Every field of a CDR `TwistStamped`.
pub fn decode_twist_stamped(bytes: &[u8]) -> Option<(Header, Twist)> {
    if bytes.len() < 4 || bytes[..4] != CDR_LE {
        return None;
    }
    let body = &bytes[4..];
    let u32_at = |o: usize| body.get(o..o + 4).map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")));
    let sec = u32_at(0)? as i32;
    let nanosec = u32_at(4)?;
    let len = u32_at(8)? as usize;
    let string = body.get(12..12usize.checked_add(len)?)?;
    let (nul, text) = string.split_last()?;
    if *nul != 0 || len == 0 {
        return None;
    }
    if text.contains(&0) {
        return None;
    }
    let frame_id = String::from_utf8(text.to_vec()).ok()?;
    let twist_at = (12 + len).div_ceil(8) * 8;
    let twist = read_twist(body.get(twist_at..)?)?;
    if sec < 0 || nanosec >= 1_000_000_000 {
        return None;
    }
    Some((Header { stamp_ns: sec as u64 * 1_000_000_000 + nanosec as u64, frame_id }, twist))
}

#[cfg(test)]
mod tests {
    use super::*;

    const CMD: VelocityCommand = VelocityCommand { frame_seq: 3, linear_x: 0.5, angular_z: -0.25, stop: None };

    #[test]
    fn twist_is_the_cdr_layout_ros_expects() {
        let b = encode_twist(&CMD);
        assert_eq!(b.len(), 52);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..12], &0.5f64.to_le_bytes());
        assert!(b[12..44].iter().all(|x| *x == 0), "linear y, z and angular x, y are zero");
        assert_eq!(&b[44..52], &(-0.25f64).to_le_bytes());
        assert_eq!(decode_twist(&b), Some((0.5, -0.25)));
        assert_eq!(decode_twist(&b[..51]), None);
    }

    #[test]
    fn twist_stamped_pads_the_frame_id_to_the_doubles_alignment() {
        let stamp_ns = 1_765_000_000_123_456_789;
        // "base_link" + NUL = 10 bytes after 12 of stamp and length: 22 → the doubles start at 24.
        let h = Header { stamp_ns, frame_id: "base_link".into() };
        let b = encode_twist_stamped(&CMD, &h);
        assert_eq!(b.len(), 4 + 24 + 48);
        assert_eq!(&b[4..8], &1_765_000_000i32.to_le_bytes());
        assert_eq!(&b[8..12], &123_456_789u32.to_le_bytes());
        assert_eq!(&b[12..16], &10u32.to_le_bytes());
        assert_eq!(&b[16..26], b"base_link\0");
        assert_eq!(&b[26..28], &[0, 0]);
        assert_eq!(&b[28..36], &0.5f64.to_le_bytes());
        assert_eq!(&b[68..76], &(-0.25f64).to_le_bytes());
        let (back, twist) = decode_twist_stamped(&b).unwrap();
        assert_eq!(back, h);
        assert_eq!(twist, Twist { linear: [0.5, 0.0, 0.0], angular: [0.0, 0.0, -0.25] });
        // An empty frame id is the NUL alone: 13 bytes, padded to 16.
        let e = encode_twist_stamped(&CMD, &Header { stamp_ns, frame_id: String::new() });
        assert_eq!(e.len(), 4 + 16 + 48);
        assert_eq!(decode_twist_stamped(&e).unwrap().0.frame_id, "");
        // Truncated or without the NUL: not a TwistStamped.
        assert_eq!(decode_twist_stamped(&b[..b.len() - 1]), None);
        let mut no_nul = b.clone();
        no_nul[25] = b'x';
        assert_eq!(decode_twist_stamped(&no_nul), None);
    }
}
