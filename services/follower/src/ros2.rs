//! The velocity command for a ROS 2 base, over either way robots put ROS 2 on
//! zenoh (`[follower.ros2] transport`):
//!
//! - **`bridge`**: zenoh-bridge-ros2dds maps the ROS topic `/cmd_vel` to the
//!   zenoh key `cmd_vel`, prefixed by the bridge's namespace (`{robot}/cmd_vel`
//!   with `namespace: "/<robot>"`). The payload is the CDR message alone.
//! - **`rmw_zenoh`** (ROS 2 Jazzy and later, no bridge): the base's nodes are
//!   zenoh sessions themselves, and rpf speaks to them as a ROS 2 publisher
//!   would. Built from rmw_zenoh's own source (github.com/ros2/rmw_zenoh):
//!   - the key is `<domain id>/<topic without leading or trailing slash>/<type
//!     name>/<type hash>` (`TopicInfo::TopicInfo`, `rmw_zenoh_cpp/src/detail/
//!     liveliness_utils.cpp` at 3411fdec149fe0c932f24d4d79ef908eb81d7482);
//!   - every sample carries an attachment, or the subscription drops it ("Unable
//!     to obtain attachment", `rmw_subscription_data.cpp` at
//!     a72659a6a65404a4ed43b7f41a6fc514d737e602): the sequence number (int64),
//!     the source timestamp (int64, ns) and the publisher's 16-byte GID, in
//!     zenoh-ext's serialization: two little-endian int64s, then the array as a
//!     LEB128 length and its bytes (`AttachmentData::serialize_to_zbytes`,
//!     `attachment_helpers.cpp` at 534747dca92adf15e1b1b975123037ca278db5ba);
//!   - the ROS graph (`ros2 node list`, `ros2 topic info`) is made of liveliness
//!     tokens `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|…>/<enclave>/
//!     <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`, '/' in a name mangled
//!     to '%', and the GID is the XXH3-128 of the entity's token
//!     (`Entity::Entity`, `liveliness_utils.cpp`, same commit).
//!
//! The type hashes are ROS 2 Jazzy's (`ros2 topic info -v` prints them); a
//! distro with other ones sets `type_hash`.

use serde::{Deserialize, Serialize};

use crate::twist::Ros2Message;

/// How the command reaches the base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ros2Transport {
    /// zenoh-bridge-ros2dds (or zenoh-plugin-ros2dds): the CDR payload on `bridge_key`.
    #[default]
    Bridge,
    /// rmw_zenoh: rmw_zenoh's key, attachment and graph tokens.
    RmwZenoh,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    pub transport: Ros2Transport,
    pub message: Ros2Message,
    /// bridge: the zenoh key (`{robot}` is replaced by the robot name).
    pub bridge_key: String,
    /// rmw_zenoh: the ROS 2 topic, absolute (`/diff_drive_controller/cmd_vel`) or relative to `namespace`.
    pub topic: String,
    /// rmw_zenoh: the node's namespace (`{robot}` is replaced by the robot name).
    pub namespace: String,
    /// rmw_zenoh: the node name the ROS graph shows.
    pub node: String,
    /// rmw_zenoh: ROS_DOMAIN_ID.
    pub domain_id: u32,
    /// TwistStamped's `header.frame_id`.
    pub frame_id: String,
    /// rmw_zenoh: the message's type hash, when the robot's distro has another one than Jazzy's ("": Jazzy's).
    pub type_hash: String,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Ros2Config {
            transport: Ros2Transport::Bridge,
            message: Ros2Message::Twist,
            bridge_key: "{robot}/cmd_vel".into(),
            topic: "cmd_vel".into(),
            namespace: "/".into(),
            node: "rpf_follower".into(),
            domain_id: 0,
            frame_id: "base_link".into(),
            type_hash: String::new(),
        }
    }
}

/// rmw_zenoh's type name (`<package>::msg::dds_::<Type>_`) and Jazzy's type hash of a message.
pub fn type_of(message: Ros2Message) -> (&'static str, &'static str) {
    match message {
        Ros2Message::Twist => ("geometry_msgs::msg::dds_::Twist_", "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"),
        Ros2Message::TwistStamped => ("geometry_msgs::msg::dds_::TwistStamped_", "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"),
    }
}

/// The QoS rpf's publisher declares in its graph token: reliable, volatile,
/// keep last 10 (rclcpp's usual depth for commands). rmw_zenoh writes only
/// the fields that differ from its defaults (reliable, volatile, keep last
/// 42, infinite durations, automatic liveliness): `qos_to_keyexpr`.
pub const PUBLISHER_QOS: &str = "::,10:,:,:,,";

/// rmw_zenoh's `mangle_name`: '/' would split a key, so it becomes '%'.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// A namespace as ROS 2 writes it: absolute, no trailing slash ("/" alone for none).
fn normalized_namespace(ns: &str) -> String {
    let inner = ns.trim_matches('/');
    if inner.is_empty() {
        "/".into()
    } else {
        format!("/{inner}")
    }
}

/// Where the command goes over rmw_zenoh, and how rpf shows up in the ROS graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RmwEndpoint {
    pub domain_id: u32,
    /// Fully qualified topic, e.g. `/cmd_vel` or `/bot/cmd_vel`.
    pub topic: String,
    pub namespace: String,
    pub node: String,
    pub type_name: &'static str,
    pub type_hash: String,
}

/// The node's and the publisher's entity ids in the token (a process-wide counter in rmw_zenoh).
pub const NODE_ID: u64 = 0;
pub const PUBLISHER_ID: u64 = 1;

impl RmwEndpoint {
    pub fn new(config: &Ros2Config, robot: &str) -> Result<RmwEndpoint, Ros2Error> {
        let namespace = normalized_namespace(&config.namespace.replace("{robot}", robot));
        let topic = config.topic.replace("{robot}", robot);
        let bad = |what: &str, value: &str| Ros2Error::Name { what: what.into(), value: value.into() };
        if topic.trim_matches('/').is_empty() || topic.contains("//") || topic.starts_with('~') {
            return Err(bad("topic", &topic));
        }
        if config.node.is_empty() || config.node.contains('/') {
            return Err(bad("node", &config.node));
        }
        let topic = if topic.starts_with('/') {
            topic.trim_end_matches('/').to_string()
        } else {
            let base = if namespace == "/" { String::new() } else { namespace.clone() };
            format!("{base}/{}", topic.trim_end_matches('/'))
        };
        let (type_name, jazzy_hash) = type_of(config.message);
        let type_hash = if config.type_hash.is_empty() { jazzy_hash.to_string() } else { config.type_hash.clone() };
        Ok(RmwEndpoint { domain_id: config.domain_id, topic, namespace, node: config.node.clone(), type_name, type_hash })
    }

    /// The data key: `<domain>/<topic>/<type>/<hash>`.
    pub fn key_expr(&self) -> String {
        format!("{}/{}/{}/{}", self.domain_id, self.topic.trim_matches('/'), self.type_name, self.type_hash)
    }

    fn entity_prefix(&self, zid: &str, id: u64, kind: &str) -> String {
        // The enclave: rpf runs without ROS security, so the default "/".
        format!("@ros2_lv/{}/{zid}/{NODE_ID}/{id}/{kind}/{}/{}/{}", self.domain_id, mangle("/"), mangle(&self.namespace), mangle(&self.node))
    }

    /// The node's liveliness token (`ros2 node list`).
    pub fn node_token(&self, zid: &str) -> String {
        self.entity_prefix(zid, NODE_ID, "NN")
    }

    /// The publisher's liveliness token (`ros2 topic info`).
    pub fn publisher_token(&self, zid: &str) -> String {
        format!(
            "{}/{}/{}/{}/{PUBLISHER_QOS}",
            self.entity_prefix(zid, PUBLISHER_ID, "MP"),
            mangle(&self.topic),
            mangle(self.type_name),
            mangle(&self.type_hash)
        )
    }
}

/// The GID rmw_zenoh gives an entity: XXH3-128 of its token, low then high 64 bits, little endian.
pub fn gid(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut g = [0u8; 16];
    g[..8].copy_from_slice(&(h as u64).to_le_bytes());
    g[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    g
}

/// The attachment of every rmw_zenoh sample.
pub fn attachment(sequence_number: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    let mut out = Vec::with_capacity(33);
    out.extend_from_slice(&sequence_number.to_le_bytes());
    out.extend_from_slice(&source_timestamp_ns.to_le_bytes());
    // LEB128 of 16 is the single byte 16.
    out.push(gid.len() as u8);
    out.extend_from_slice(gid);
    out
}

#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("[follower.ros2] {what} {value:?} is not a ROS 2 name rpf can publish under")]
    Name { what: String, value: String },
    #[error("ROS 2 command on {key}")]
    Zenoh {
        key: String,
        #[source]
        source: zenoh::Error,
    },
}

/// The publisher of the ROS 2 command, on either transport.
pub struct Ros2Publisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    key: String,
    message: Ros2Message,
    frame_id: String,
    /// rmw_zenoh only: the publisher's GID, its last sequence number, and the graph tokens (undeclared on drop).
    rmw: Option<RmwState>,
}

struct RmwState {
    gid: [u8; 16],
    sequence_number: i64,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl Ros2Publisher {
    pub async fn declare(session: &zenoh::Session, robot: &str, config: &Ros2Config) -> Result<Ros2Publisher, Ros2Error> {
        let (key, rmw) = match config.transport {
            Ros2Transport::Bridge => (config.bridge_key.replace("{robot}", robot), None),
            Ros2Transport::RmwZenoh => {
                let endpoint = RmwEndpoint::new(config, robot)?;
                (endpoint.key_expr(), Some(endpoint))
            }
        };
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::RealTime)
            .express(true)
            .await
            .map_err(|source| Ros2Error::Zenoh { key: key.clone(), source })?;
        let rmw = match rmw {
            None => None,
            Some(endpoint) => {
                let zid = session.zid().to_string();
                let publisher_token = endpoint.publisher_token(&zid);
                let mut tokens = Vec::new();
                for token in [endpoint.node_token(&zid), publisher_token.clone()] {
                    let t = session.liveliness().declare_token(token.clone()).await.map_err(|source| Ros2Error::Zenoh { key: token, source })?;
                    tokens.push(t);
                }
                Some(RmwState { gid: gid(&publisher_token), sequence_number: 0, _tokens: tokens })
            }
        };
        Ok(Ros2Publisher { publisher, key, message: config.message, frame_id: config.frame_id.clone(), rmw })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// One command; `stamp_ns` is the capture time of the frame it answers (TwistStamped's stamp).
    pub async fn send(&mut self, cmd: &rpf_proto::VelocityCommand, stamp_ns: u64) -> Result<(), Ros2Error> {
        let payload = crate::twist::encode(self.message, cmd, &crate::twist::Header { stamp_ns, frame_id: self.frame_id.clone() });
        let put = self.publisher.put(payload);
        let put = match self.rmw.as_mut() {
            None => put,
            Some(rmw) => {
                rmw.sequence_number += 1;
                put.attachment(attachment(rmw.sequence_number, rpf_proto::now_ns() as i64, &rmw.gid))
            }
        };
        put.await.map_err(|source| Ros2Error::Zenoh { key: self.key.clone(), source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rmw(topic: &str, namespace: &str) -> RmwEndpoint {
        RmwEndpoint::new(&Ros2Config { transport: Ros2Transport::RmwZenoh, topic: topic.into(), namespace: namespace.into(), ..Ros2Config::default() }, "bot")
            .unwrap()
    }

    #[test]
    fn keys_are_rmw_zenohs_for_plain_namespaced_and_absolute_topics() {
        let twist = "geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";
        assert_eq!(rmw("cmd_vel", "/").key_expr(), format!("0/cmd_vel/{twist}"));
        assert_eq!(rmw("cmd_vel", "/{robot}").key_expr(), format!("0/bot/cmd_vel/{twist}"));
        assert_eq!(rmw("/diff_drive_controller/cmd_vel", "/{robot}").key_expr(), format!("0/diff_drive_controller/cmd_vel/{twist}"));
        let e = rmw("cmd_vel", "bot/");
        assert_eq!((e.topic.as_str(), e.namespace.as_str()), ("/bot/cmd_vel", "/bot"));
        assert!(
            RmwEndpoint::new(&Ros2Config { topic: "~/cmd_vel".into(), ..Ros2Config::default() }, "bot").is_err(),
            "private topics need the node's name: refused"
        );
        assert!(RmwEndpoint::new(&Ros2Config { topic: "/".into(), ..Ros2Config::default() }, "bot").is_err());
    }

    #[test]
    fn graph_tokens_have_rmw_zenohs_thirteen_fields_and_the_gid_is_their_hash() {
        let e = RmwEndpoint::new(
            &Ros2Config { transport: Ros2Transport::RmwZenoh, message: Ros2Message::TwistStamped, namespace: "/bot".into(), ..Ros2Config::default() },
            "bot",
        )
        .unwrap();
        assert_eq!(e.node_token("a1b2"), "@ros2_lv/0/a1b2/0/0/NN/%/%bot/rpf_follower");
        let p = e.publisher_token("a1b2");
        assert_eq!(
            p,
            "@ros2_lv/0/a1b2/0/1/MP/%/%bot/rpf_follower/%bot%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64/::,10:,:,:,,"
        );
        assert_eq!(p.split('/').count(), 13, "AdminSpace … TopicQoS");
        // The reference vectors of XXH3-128 (xxhash's sanity tests): empty input, seed 0.
        let empty = xxhash_rust::xxh3::xxh3_128(b"");
        assert_eq!(empty, 0x99aa06d3014798d86001c324468d497f);
        let g = gid(&p);
        let h = xxhash_rust::xxh3::xxh3_128(p.as_bytes());
        assert_eq!(u64::from_le_bytes(g[..8].try_into().unwrap()), h as u64);
        assert_eq!(u64::from_le_bytes(g[8..].try_into().unwrap()), (h >> 64) as u64);
    }

    #[test]
    fn the_attachment_is_two_int64s_and_a_length_prefixed_gid() {
        let g: [u8; 16] = std::array::from_fn(|i| i as u8 + 1);
        let a = attachment(7, 1_765_000_000_000_000_000, &g);
        assert_eq!(a.len(), 8 + 8 + 1 + 16);
        assert_eq!(&a[..8], &7i64.to_le_bytes());
        assert_eq!(&a[8..16], &1_765_000_000_000_000_000i64.to_le_bytes());
        assert_eq!(a[16], 16);
        assert_eq!(&a[17..], &g);
    }
}
