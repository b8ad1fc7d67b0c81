use std::process::ExitCode;

use clap::Parser;
use rpf_runtime::ServiceArgs;

/// rpf trainer service.
#[derive(Parser)]
#[command(name = "rpf-trainer", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // The config is still checked, so a broken file is reported now, not later.
    if let Err(e) = rpf_runtime::load_section::<rpf_trainer::TrainerConfig>(args.service.config.as_deref(), "trainer") {
        eprintln!("rpf-trainer: {e}");
        return ExitCode::FAILURE;
    }
    rpf_runtime::not_implemented("trainer", 6)
}
