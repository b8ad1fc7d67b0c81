//! The command as a ROS 2 `geometry_msgs/msg/Twist`, CDR-encoded (little
//! endian, with the 4-byte encapsulation header), so a robot base behind a
//! zenoh ROS 2 bridge or rmw_zenoh consumes it as is:
//! `linear {x y z}`, `angular {x y z}`, six f64.
//!
//! Keys (`[follower] ros2_key`):
//! - zenoh-bridge-ros2dds maps the ROS topic `/cmd_vel` to the zenoh key
//!   `cmd_vel` (prefixed by the bridge's namespace if it has one): the default;
//! - rmw_zenoh (Jazzy and later) uses
//!   `<domain id>/<topic>/geometry_msgs::msg::dds_::Twist_/<type hash>`, e.g.
//!   `0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_…` with the type hash
//!   `ros2 topic info -v /cmd_vel` prints on that robot; set that key, and
//!   note rmw_zenoh also expects its liveliness token for the publisher.

use rpf_proto::VelocityCommand;

/// CDR little-endian encapsulation: representation id 0x0001, options 0.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

pub fn encode_twist(cmd: &VelocityCommand) -> Vec<u8> {
    let mut out = Vec::with_capacity(52);
    out.extend_from_slice(&CDR_LE);
    for v in [cmd.linear_x as f64, 0.0, 0.0, 0.0, 0.0, cmd.angular_z as f64] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// (linear x, angular z) back from a CDR `Twist` (for tests and monitors).
pub fn decode_twist(bytes: &[u8]) -> Option<(f64, f64)> {
    if bytes.len() != 52 || bytes[..4] != CDR_LE {
        return None;
    }
    let f = |i: usize| f64::from_le_bytes(bytes[4 + 8 * i..12 + 8 * i].try_into().expect("8 bytes"));
    Some((f(0), f(5)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_is_the_cdr_layout_ros_expects() {
        let b = encode_twist(&VelocityCommand { frame_seq: 3, linear_x: 0.5, angular_z: -0.25, stop: None });
        assert_eq!(b.len(), 52);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..12], &0.5f64.to_le_bytes());
        assert!(b[12..44].iter().all(|x| *x == 0), "linear y, z and angular x, y are zero");
        assert_eq!(&b[44..52], &(-0.25f64).to_le_bytes());
        assert_eq!(decode_twist(&b), Some((0.5, -0.25)));
        assert_eq!(decode_twist(&b[..51]), None);
    }
}
