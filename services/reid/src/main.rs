use std::process::ExitCode;

use clap::Parser;
use rpf_runtime::ServiceArgs;

/// rpf reid service.
#[derive(Parser)]
#[command(name = "rpf-reid", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // The config is still checked, so a broken file is reported now, not later.
    if let Err(e) = rpf_runtime::load_section::<rpf_reid::ReidConfig>(args.service.config.as_deref(), "reid") {
        eprintln!("rpf-reid: {e}");
        return ExitCode::FAILURE;
    }
    rpf_runtime::not_implemented("reid", 5)
}
