use std::process::ExitCode;

use clap::Parser;
use rpf_runtime::ServiceArgs;

/// rpf perception service.
#[derive(Parser)]
#[command(name = "rpf-perception", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // The config is still checked, so a broken file is reported now, not later.
    if let Err(e) = rpf_runtime::load_section::<rpf_perception::PerceptionConfig>(args.service.config.as_deref(), "perception") {
        eprintln!("rpf-perception: {e}");
        return ExitCode::FAILURE;
    }
    rpf_runtime::not_implemented("perception", 3)
}
