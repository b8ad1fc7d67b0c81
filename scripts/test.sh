#!/usr/bin/env bash
# The whole test suite, from a fresh machine: set-up, build every binary, run every test.
# Tests read real models and recordings from ../shared (override with RPF_SHARED).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
scripts/setup.sh
# Multi-process tests spawn the service binaries, so they are built first.
# --all-targets builds the bins with the same feature set as the tests, so nothing builds twice.
cargo build --release --workspace --all-targets
cargo test --release --workspace --no-fail-fast "$@"
