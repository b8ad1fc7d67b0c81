use std::process::ExitCode;

use clap::Parser;
use rpf_runtime::ServiceArgs;

/// rpf tracker service.
#[derive(Parser)]
#[command(name = "rpf-tracker", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // The config is still checked, so a broken file is reported now, not later.
    if let Err(e) = rpf_runtime::load_section::<rpf_tracker::TrackerConfig>(args.service.config.as_deref(), "tracker") {
        eprintln!("rpf-tracker: {e}");
        return ExitCode::FAILURE;
    }
    rpf_runtime::not_implemented("tracker", 4)
}
