#!/usr/bin/env bash
# The whole test suite, from a fresh machine: set-up, build every binary, run every test.
# Tests read real models and recordings from ../shared (override with RPF_SHARED).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
scripts/setup.sh
# Multi-process tests spawn the service binaries, so they are built first.
cargo build --release --workspace --bins
cargo test --release --workspace "$@"
