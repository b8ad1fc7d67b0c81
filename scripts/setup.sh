#!/usr/bin/env bash
# Idempotent set-up of everything rpf needs on a fresh Debian machine:
#   - ffmpeg (camera service decodes video and V4L2 through it) and openssl (TLS certificates),
#   - a Python venv with the pinned torch and onnxruntime wheels, cached under
#     ~/.cache/rpf keyed on scripts/requirements.txt and the Python version,
#   - the .rpf/ links that .cargo/config.toml resolves libtorch and ONNX Runtime through,
#   - target/ as a link to a cargo target dir cached under ~/.cache/rpf, keyed on
#     the toolchain and the venv (cargo's own fingerprints handle everything else).
# Safe to run any number of times; a second run does nothing but check.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cache=${RPF_CACHE:-${HOME:-/root}/.cache/rpf}
python=${RPF_PYTHON:-python3}
mkdir -p "$cache" "$root/.rpf"

say() { printf '[setup] %s\n' "$*" >&2; }

# --- ffmpeg, openssl ------------------------------------------------------------
# ffmpeg: the camera decodes video through it; openssl: deploy/tls/make-certs.sh (and its test).
missing=""
{ command -v ffmpeg >/dev/null 2>&1 && command -v ffprobe >/dev/null 2>&1; } || missing="ffmpeg"
command -v openssl >/dev/null 2>&1 || missing="$missing openssl"
if [ -n "$missing" ]; then
    say "installing ${missing# } from Debian"
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

# --- Python venvs ---------------------------------------------------------------
pyver=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')

# make_venv DIR REQUIREMENTS WHAT: a venv with those requirements, made once (marked
# complete only when pip succeeded, so an interrupted install is redone).
make_venv() {
    if [ ! -f "$1/.complete" ]; then
        say "creating $3 $1"
        rm -rf "$1"
        "$python" -m venv "$1"
        "$1/bin/pip" install -q --disable-pip-version-check -r "$2"
        touch "$1/.complete"
    fi
}

key=$( (cat "$root/scripts/requirements.txt"; echo "py$pyver") | sha256sum | cut -c1-12)
venv="$cache/venv-py$pyver-$key"
make_venv "$venv" "$root/scripts/requirements.txt" "Python venv (torch, onnxruntime; a few GB, once)"
ln -sfn "$venv" "$root/.rpf/venv"

# Tools the tests check rpf's output with, kept apart from the torch venv (so adding
# one neither reinstalls torch nor invalidates the cargo cache): the `mcap` reader and
# a JSON Schema validator, which read a recording the way a tool that is not rpf does.
tools_key=$( (cat "$root/scripts/requirements-tools.txt"; echo "py$pyver") | sha256sum | cut -c1-12)
tools="$cache/tools-py$pyver-$tools_key"
make_venv "$tools" "$root/scripts/requirements-tools.txt" "the test tools' venv"
ln -sfn "$tools" "$root/.rpf/tools"

torch_dir=$("$venv/bin/python" - <<'PY'
import os, sys, torch
if torch.__version__.split("+")[0] != "2.15.0":
    sys.exit(f"tch 0.27 needs torch 2.15.0, the venv has {torch.__version__}")
if not torch._C._GLIBCXX_USE_CXX11_ABI:
    sys.exit("this torch wheel does not use the C++11 ABI that .cargo/config.toml declares")
print(os.path.dirname(torch.__file__))
PY
)
ort_dir=$("$venv/bin/python" -c 'import os, onnxruntime; print(os.path.join(os.path.dirname(onnxruntime.__file__), "capi"))')
[ -f "$ort_dir/libonnxruntime.so.1.31.1" ] || { say "no libonnxruntime.so.1.31.1 in $ort_dir"; exit 1; }
ln -sfn "$torch_dir" "$root/.rpf/torch"
ln -sfn "$ort_dir" "$root/.rpf/onnxruntime"

# --- cargo target dir, cached outside the clone ------------------------------------
tkey=$( (rustc --version; echo "$key") | sha256sum | cut -c1-12)
target="$cache/target-$tkey"
mkdir -p "$target"
if [ -L "$root/target" ] || [ ! -e "$root/target" ]; then
    ln -sfn "$target" "$root/target"
else
    say "keeping the existing target/ directory (not a link to $target)"
fi

# --- the vendored zenoh-link-tls, at a path that is the same for every clone -------
# Cargo identifies a path dependency by its path, so `[patch] … path = "vendor/…"`
# in a fresh clone is a new crate to the cached target dir: it and everything above
# it (zenoh, every rpf crate) rebuild, minutes on two cores. A copy under the cache,
# keyed on its files, has one path for all clones; scripts/cargo-env.sh points
# cargo's [patch] at it (a --config patch takes precedence over the manifest's).
vkey=$(cd "$root/vendor/zenoh-link-tls" && find . -type f -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -c1-12)
vendored="$cache/vendor/zenoh-link-tls-$vkey"
if [ ! -f "$vendored/.complete" ]; then
    rm -rf "$vendored"
    mkdir -p "$vendored"
    cp -R "$root/vendor/zenoh-link-tls/." "$vendored/"
    touch "$vendored/.complete"
fi
ln -sfn "$vendored" "$root/.rpf/zenoh-link-tls"
say "ready: venv $venv, target $(readlink -f "$root/target")"
