#!/usr/bin/env bash
# The main job, from a fresh machine: set-up, build, and `rpf demo` on the shared demo video.
# Extra arguments go to `rpf demo` (see `target/release/rpf demo --help`).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
scripts/setup.sh
source scripts/cargo-env.sh
cargo build --release --workspace --bins
exec target/release/rpf demo "$@"
