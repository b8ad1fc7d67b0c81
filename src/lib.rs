//! The `rpf` tool's library: one module per subcommand (the binary,
//! src/main.rs, only parses the command line and dispatches), and what
//! several of them share:
//!
//! - [`launch`]: the plan of `rpf launch` (router and services as children of
//!   [`rpf_supervisor`]);
//! - [`realtime`]: the realtime harness: the deployed stack on a recording,
//!   with what every topic said collected for scoring (`rpf demo`,
//!   `rpf eval follow --mode realtime`, `rpf bench pipeline`);
//! - [`monitor`]: the live view of services and topics over zenoh.

pub mod bench;
pub mod demo;
pub mod detect;
pub mod doctor;
pub mod eval;
pub mod follow;
pub mod launch;
pub mod monitor;
pub mod ocl;
pub mod orientation;
pub mod realtime;
pub mod record;
pub mod router;
pub mod track;
pub mod view;
