#!/usr/bin/env bash
# The test suite, from a fresh machine: set-up, formatting, lint, build every binary, run the tests.
# Tests read real models and recordings from ../shared (override with RPF_SHARED).
#
#   scripts/test.sh            the default tier (what CI runs: .ci/run calls it)
#   scripts/test.sh --slow     also the slow tier: the accuracy floors that need whole
#                              PETS09 tables or OCL runs (tests marked `#[ignore = "slow tier…"]`);
#                              run it before resolving an issue that changes accuracy
# Further arguments go to `cargo test` (e.g. `scripts/test.sh -p rpf-reid`).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
slow=()
args=()
for a in "$@"; do
  if [[ $a == --slow ]]; then slow=(-- --include-ignored); else args+=("$a"); fi
done
scripts/setup.sh
source scripts/cargo-env.sh
# Only the tests need these, from Debian: chromium for the live view's browser test
# (tests/live_view.rs), systemd's systemd-analyze to rate and verify the units (tests/deploy.rs).
need=""
command -v chromium >/dev/null 2>&1 || need="chromium"
command -v systemd-analyze >/dev/null 2>&1 || need="$need systemd"
if [ -n "$need" ]; then
  echo "[test] installing ${need# } from Debian" >&2
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $need >/dev/null
fi
# Formatting first: it takes a second and names the files that differ (rustfmt.toml).
cargo fmt --all --check
# Lint: clippy with warnings as errors (workspace lints in Cargo.toml say what is allowed and why).
cargo clippy --release --workspace --all-targets -- -D warnings
# Multi-process tests spawn the service binaries, so they are built first.
# --all-targets builds the bins with the same feature set as the tests, so nothing builds twice.
cargo build --release --workspace --all-targets
# A failing run's output is long, and a reader of its tail (CI shows one) would miss
# why a test failed: the failures' messages are repeated at the end.
log=$(mktemp -t rpf-test.XXXXXX)
status=0
cargo test --release --workspace --no-fail-fast "${args[@]}" "${slow[@]}" 2>&1 | tee "$log" || status=$?
if [ "$status" -ne 0 ]; then
  echo "[test] failed (exit $status); the failing tests and their messages again:" >&2
  grep -E "^test .* FAILED$" "$log" >&2 || true
  # Each failure's block (what the test printed, then its panic), its last 40 lines
  # less the backtrace's frames.
  awk '/^---- .* ----$/ { flush(); name = $0; n = 0; next }
       /^failures:$/ { flush(); name = ""; next }
       /^ +[0-9]+: |^ +at / { next }
       name != "" { buf[n++] = $0 }
       function flush(  i) { if (name == "") return; print name; for (i = (n > 40 ? n - 40 : 0); i < n; i++) print buf[i] }
       END { flush() }' "$log" >&2 || true
fi
rm -f "$log"
exit "$status"
