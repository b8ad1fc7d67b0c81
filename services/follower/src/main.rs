use std::process::ExitCode;

use clap::Parser;
use rpf_runtime::ServiceArgs;

/// rpf follower service.
#[derive(Parser)]
#[command(name = "rpf-follower", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // The config is still checked, so a broken file is reported now, not later.
    if let Err(e) = rpf_runtime::load_section::<rpf_follower::FollowerConfig>(args.service.config.as_deref(), "follower") {
        eprintln!("rpf-follower: {e}");
        return ExitCode::FAILURE;
    }
    rpf_runtime::not_implemented("follower", 8)
}
