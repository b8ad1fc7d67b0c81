//! Key expressions, built in one place.
//!
//! - data:       `rpf/<robot>/<service>/<topic>`
//! - stats:      `rpf/<robot>/<service>/stats` (a queryable)
//! - liveliness: `rpf/<robot>/alive/<service>/<instance-id>`
//!
//! Chunks are plain words (no `@`, no wildcards), so two robots under different
//! names never see each other's data.

pub const ROOT: &str = "rpf";
pub const ALIVE: &str = "alive";
pub const STATS: &str = "stats";

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("{what} {value:?} is not a valid key chunk: use letters, digits, '-' and '_' only")]
    BadChunk { what: &'static str, value: String },
}

fn check_chunk(what: &'static str, value: &str) -> Result<(), KeyError> {
    let ok = !value.is_empty() && value != ALIVE && value.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(KeyError::BadChunk { what, value: value.to_string() })
    }
}

/// The keys of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    robot: String,
}

impl Keys {
    pub fn new(robot: &str) -> Result<Keys, KeyError> {
        check_chunk("robot name", robot)?;
        Ok(Keys { robot: robot.to_string() })
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// `rpf/<robot>/<service>/<topic>`.
    pub fn topic(&self, service: &str, topic: &str) -> String {
        format!("{ROOT}/{}/{service}/{topic}", self.robot)
    }

    /// `rpf/<robot>/<service>/stats`.
    pub fn stats(&self, service: &str) -> String {
        self.topic(service, STATS)
    }

    /// `rpf/<robot>/*/stats`: every service's stats queryable.
    pub fn all_stats(&self) -> String {
        format!("{ROOT}/{}/*/{STATS}", self.robot)
    }

    /// `rpf/<robot>/alive/<service>/<instance>`, instance as 16 hex digits.
    pub fn liveliness(&self, service: &str, instance: u64) -> String {
        format!("{ROOT}/{}/{ALIVE}/{service}/{instance:016x}", self.robot)
    }

    /// `rpf/<robot>/alive/<service>/*`: every instance of one service.
    pub fn service_liveliness(&self, service: &str) -> String {
        format!("{ROOT}/{}/{ALIVE}/{service}/*", self.robot)
    }

    /// `rpf/<robot>/alive/**`.
    pub fn all_liveliness(&self) -> String {
        format!("{ROOT}/{}/{ALIVE}/**", self.robot)
    }

    /// `rpf/<robot>/*/*`: every data topic (and nothing under `alive/`).
    pub fn all_topics(&self) -> String {
        format!("{ROOT}/{}/*/*", self.robot)
    }

    /// Splits a data key of this robot into (service, topic).
    pub fn parse_topic<'a>(&self, key: &'a str) -> Option<(&'a str, &'a str)> {
        let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?.strip_prefix(self.robot.as_str())?.strip_prefix('/')?;
        let (service, topic) = rest.split_once('/')?;
        (service != ALIVE && !topic.contains('/')).then_some((service, topic))
    }

    /// Splits a liveliness key of this robot into (service, instance).
    pub fn parse_liveliness(&self, key: &str) -> Option<(String, u64)> {
        let rest = key.strip_prefix(&format!("{ROOT}/{}/{ALIVE}/", self.robot))?;
        let (service, instance) = rest.split_once('/')?;
        Some((service.to_string(), u64::from_str_radix(instance, 16).ok()?))
    }
}

/// Splits any robot's data key `rpf/<robot>/<service>/<topic>` into its three names.
pub fn split_topic_key(key: &str) -> Option<(&str, &str, &str)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let mut parts = rest.split('/');
    let (robot, service, topic) = (parts.next()?, parts.next()?, parts.next()?);
    (parts.next().is_none() && service != ALIVE).then_some((robot, service, topic))
}

/// Checks a service name used in keys.
pub fn check_service_name(name: &str) -> Result<(), KeyError> {
    check_chunk("service name", name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_have_the_documented_shape() {
        let k = Keys::new("bot-1").unwrap();
        assert_eq!(k.topic("camera", "frames"), "rpf/bot-1/camera/frames");
        assert_eq!(k.stats("reid"), "rpf/bot-1/reid/stats");
        assert_eq!(k.liveliness("camera", 0xab), "rpf/bot-1/alive/camera/00000000000000ab");
        assert_eq!(k.service_liveliness("trainer"), "rpf/bot-1/alive/trainer/*");
        assert_eq!(k.parse_topic("rpf/bot-1/camera/frames"), Some(("camera", "frames")));
        assert_eq!(k.parse_topic("rpf/bot-2/camera/frames"), None);
        assert_eq!(k.parse_topic("rpf/bot-1/alive/camera"), None);
        assert_eq!(k.parse_liveliness("rpf/bot-1/alive/camera/00000000000000ab"), Some(("camera".into(), 0xab)));
        assert_eq!(split_topic_key("rpf/bot-2/camera/frames"), Some(("bot-2", "camera", "frames")));
        assert_eq!(split_topic_key("rpf/bot-2/alive/camera/00000000000000ab"), None);
        assert_eq!(split_topic_key("rpf/bot-2/camera"), None);
        for key in [k.topic("a", "b"), k.liveliness("a", 1), k.all_topics(), k.all_liveliness()] {
            assert!(!key.contains('@'), "{key}");
            zenoh::key_expr::KeyExpr::try_from(key.as_str()).unwrap();
        }
    }

    #[test]
    fn rejects_names_that_would_break_keys() {
        for bad in ["", "a/b", "*", "a@b", "**", "alive", "x y", "$*"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
    }
}
