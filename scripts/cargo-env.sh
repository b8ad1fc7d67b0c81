# Sourced by scripts/test.sh and scripts/demo.sh after scripts/setup.sh (and by hand:
# `source scripts/cargo-env.sh` before cargo, to share their build).
# .cargo/config.toml points LIBTORCH and RPF_ORT_LIB_DIR at .rpf/ inside the clone, so
# the text of both differs from one clone to the next, and torch-sys (its C++ wrapper,
# minutes on two cores), tch and all that links them rebuild in every fresh clone that
# shares the cached target dir. The resolved paths are the same for every clone on a
# machine; cargo's [env] does not override a variable that is already set.
LIBTORCH=$(readlink -f .rpf/torch)
RPF_ORT_LIB_DIR=$(readlink -f .rpf/onnxruntime)
export LIBTORCH RPF_ORT_LIB_DIR
# The vendored zenoh-link-tls from its copy under the cache (scripts/setup.sh says
# why): every cargo command of the scripts, and of a shell that sourced this file.
RPF_ZENOH_LINK_TLS=$(readlink -f .rpf/zenoh-link-tls)
export RPF_ZENOH_LINK_TLS
cargo() { command cargo --config "patch.crates-io.zenoh-link-tls.path=\"$RPF_ZENOH_LINK_TLS\"" "$@"; }
