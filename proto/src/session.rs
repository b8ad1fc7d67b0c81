//! Opening a zenoh session: a JSON5 config file, then command-line overrides.

use std::path::PathBuf;

/// Zenoh connection arguments shared by every rpf binary.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh JSON5 config file (default: client of the local router, multicast scouting off).
    #[arg(long = "zenoh-config", value_name = "FILE", env = "RPF_ZENOH_CONFIG")]
    pub config: Option<PathBuf>,
    /// Zenoh mode: client, peer or router.
    #[arg(long, value_name = "MODE")]
    pub mode: Option<String>,
    /// Endpoint(s) to connect to, e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint(s) to listen on.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Any zenoh config key, as zenohd's `--cfg`: `KEY:JSON5`, e.g.
    /// `transport/auth/usrpwd/dictionary_file:"/etc/rpf/zenoh-users.txt"` (repeatable).
    #[arg(long = "zenoh-cfg", value_name = "KEY:JSON5")]
    pub cfg: Vec<String>,
    /// User name for zenoh's user/password authentication (deploy/: one user per service).
    #[arg(long = "zenoh-user", value_name = "USER", env = "RPF_ZENOH_USER")]
    pub user: Option<String>,
    /// Its password. From the environment (an EnvironmentFile under systemd), never the command line.
    #[arg(skip = std::env::var("RPF_ZENOH_PASSWORD").ok())]
    pub password: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("zenoh config {path}")]
    ConfigFile {
        path: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("zenoh config key {key}")]
    ConfigKey {
        key: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("--zenoh-cfg {arg:?}: expected KEY:JSON5_VALUE")]
    ConfigArg { arg: String },
    #[error("zenoh user {user:?} has no password: set RPF_ZENOH_PASSWORD")]
    NoPassword { user: String },
    #[error("cannot open zenoh session ({mode}, connect {connect:?}, listen {listen:?})")]
    Open {
        mode: String,
        connect: Vec<String>,
        listen: Vec<String>,
        #[source]
        source: zenoh::Error,
    },
}

/// The largest message a session or router of rpf reassembles (zenoh's
/// `transport/link/rx/max_message_size`; zenoh's default is 1 GiB, so one
/// hostile client could make a router and every subscriber buffer a gigabyte
/// per message). rpf's largest are a raw 1920×1080 RGB frame (6.2 MB), a
/// sample batch of 64 patches (6.3 MB) and OSNet's weights (a few MB); larger
/// messages are dropped where they arrive. A config file that sets the key
/// keeps its own value.
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// zenoh 1.10's own default for that key.
const ZENOH_DEFAULT_MAX_MESSAGE_BYTES: usize = 1 << 30;

/// The built-in default: a client of the router on this host, no multicast.
pub const DEFAULT_CLIENT_CONFIG: &str = r#"{
  mode: "client",
  connect: { endpoints: ["tcp/127.0.0.1:7447"], timeout_ms: -1, exit_on_failure: false },
  scouting: { multicast: { enabled: false }, gossip: { enabled: false } },
}"#;

fn set(config: &mut zenoh::Config, key: &str, value: String) -> Result<(), SessionError> {
    config.insert_json5(key, &value).map_err(|source| SessionError::ConfigKey { key: key.to_string(), source })
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialize")
}

impl ZenohArgs {
    /// Client of `endpoint`, nothing else set.
    pub fn client_of(endpoint: &str) -> ZenohArgs {
        ZenohArgs { mode: Some("client".into()), connect: vec![endpoint.to_string()], ..Default::default() }
    }

    /// The zenoh config these arguments describe (over the built-in client default).
    pub fn to_config(&self) -> Result<zenoh::Config, SessionError> {
        self.to_config_over(DEFAULT_CLIENT_CONFIG)
    }

    /// The config file, or else the JSON5 `default`, with these arguments applied.
    pub fn to_config_over(&self, default: &str) -> Result<zenoh::Config, SessionError> {
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path).map_err(|source| SessionError::ConfigFile { path: path.display().to_string(), source })?,
            None => zenoh::Config::from_json5(default).expect("built-in config parses"),
        };
        let key = "transport/link/rx/max_message_size";
        if config.get_json(key).ok().and_then(|v| v.parse::<usize>().ok()) == Some(ZENOH_DEFAULT_MAX_MESSAGE_BYTES) {
            set(&mut config, key, MAX_MESSAGE_BYTES.to_string())?;
        }
        self.apply_overrides(&mut config)?;
        Ok(config)
    }

    /// Mode, endpoints, `--zenoh-cfg` keys and credentials on top of `config`.
    pub fn apply_overrides(&self, config: &mut zenoh::Config) -> Result<(), SessionError> {
        if let Some(mode) = &self.mode {
            set(config, "mode", format!("{mode:?}"))?;
        }
        if !self.connect.is_empty() {
            set(config, "connect/endpoints", json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set(config, "listen/endpoints", json_list(&self.listen))?;
        }
        for arg in &self.cfg {
            let (key, value) = arg.split_once(':').ok_or_else(|| SessionError::ConfigArg { arg: arg.clone() })?;
            set(config, key.trim(), value.trim().to_string())?;
        }
        if let Some(user) = &self.user {
            let password = self.password.as_ref().ok_or_else(|| SessionError::NoPassword { user: user.clone() })?;
            set(config, "transport/auth/usrpwd/user", serde_json::to_string(user).expect("string"))?;
            set(config, "transport/auth/usrpwd/password", serde_json::to_string(password).expect("string"))?;
        }
        Ok(())
    }

    /// Opens the session, saying what it tried when it fails.
    pub async fn open(&self) -> Result<zenoh::Session, SessionError> {
        let config = self.to_config()?;
        let mode = config.get_json("mode").unwrap_or_default();
        let connect = config.get_json("connect/endpoints").unwrap_or_default();
        let listen = config.get_json("listen/endpoints").unwrap_or_default();
        tracing::debug!(%mode, %connect, %listen, "opening zenoh session");
        zenoh::open(config).await.map_err(|source| SessionError::Open { mode, connect: vec![connect], listen: vec![listen], source })
    }
}

/// The built-in router: on loopback's 7447, no multicast.
pub const DEFAULT_ROUTER_CONFIG: &str = r#"{
  mode: "router",
  listen: { endpoints: ["tcp/127.0.0.1:7447"] },
  scouting: { multicast: { enabled: false }, gossip: { enabled: false } },
}"#;

/// A router config: listen on `listen`, optionally link to other routers, no multicast.
pub fn router_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, SessionError> {
    ZenohArgs { listen: listen.to_vec(), connect: connect.to_vec(), ..Default::default() }.to_config_over(DEFAULT_ROUTER_CONFIG)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_message_size_limit_is_rpfs_unless_a_key_sets_another() {
        let get = |c: &zenoh::Config| c.get_json("transport/link/rx/max_message_size").unwrap();
        assert_eq!(get(&ZenohArgs::default().to_config().unwrap()), MAX_MESSAGE_BYTES.to_string());
        assert_eq!(get(&router_config(&[], &[]).unwrap()), MAX_MESSAGE_BYTES.to_string());
        let own = ZenohArgs { cfg: vec!["transport/link/rx/max_message_size:1000".into()], ..Default::default() };
        assert_eq!(get(&own.to_config().unwrap()), "1000");
    }

    #[test]
    fn overrides_apply_on_top_of_the_default() {
        let args = ZenohArgs {
            mode: Some("peer".into()),
            connect: vec!["tcp/127.0.0.1:9000".into()],
            listen: vec!["tcp/127.0.0.1:9001".into()],
            ..Default::default()
        };
        let c = args.to_config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert!(c.get_json("connect/endpoints").unwrap().contains("127.0.0.1:9000"));
        assert!(c.get_json("listen/endpoints").unwrap().contains("127.0.0.1:9001"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
    }

    #[test]
    fn cfg_keys_and_credentials_are_set() {
        let args = ZenohArgs {
            cfg: vec!["transport/auth/usrpwd/dictionary_file:\"/tmp/users.txt\"".into()],
            user: Some("follower".into()),
            password: Some("s3cret".into()),
            ..Default::default()
        };
        let c = args.to_config().unwrap();
        assert_eq!(c.get_json("transport/auth/usrpwd/dictionary_file").unwrap(), "\"/tmp/users.txt\"");
        assert_eq!(c.get_json("transport/auth/usrpwd/user").unwrap(), "\"follower\"");
        let bad = ZenohArgs { cfg: vec!["no-colon".into()], ..Default::default() };
        assert!(bad.to_config().unwrap_err().to_string().contains("no-colon"));
        let no_pw = ZenohArgs { user: Some("camera".into()), ..Default::default() };
        assert!(no_pw.to_config().unwrap_err().to_string().contains("RPF_ZENOH_PASSWORD"));
    }

    #[test]
    fn a_missing_config_file_is_named() {
        let args = ZenohArgs { config: Some("/nonexistent/z.json5".into()), ..Default::default() };
        let err = args.to_config().unwrap_err().to_string();
        assert!(err.contains("/nonexistent/z.json5"), "{err}");
    }
}
