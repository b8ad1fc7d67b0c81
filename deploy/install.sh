#!/usr/bin/env bash
# Installs rpf on one host as systemd services, for one of the two recipes of
# deploy/README.md:
#
#   deploy/install.sh all-in-one    # everything on the robot computer
#   deploy/install.sh robot         # the robot of the split recipe (no trainer)
#   deploy/install.sh base-station  # the base station of the split recipe (trainer only)
#
# Environment: DESTDIR (stage into a directory instead of /), RPF_ROBOT (the
# robot name, default "robot"), RPF_MODELS (where the models are on this host,
# default /usr/local/share/rpf/models), RPF_BIN (built binaries, default target/release).
# Run from the repository after `cargo build --release --workspace`. Certificates
# are made once with deploy/tls/make-certs.sh, on a machine that keeps the CA's key,
# and a host's own certificate and key copied to /etc/rpf/tls/ of that host.
# Every unit runs as a user of its own (systemd DynamicUser=): no system user to add,
# and /etc/rpf's secrets stay root's, mode 0600, handed to their one service by systemd.
# An existing /etc/rpf file is kept, so running it again upgrades binaries and units only.
set -euo pipefail
role=${1:?usage: install.sh all-in-one|robot|base-station}
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
dest=${DESTDIR:-}
robot=${RPF_ROBOT:-robot}
models=${RPF_MODELS:-/usr/local/share/rpf/models}
bin=${RPF_BIN:-$root/target/release}
case $role in
    all-in-one) services="camera perception tracker reid trainer follower"; router=robot-router.json5; users="$services monitor ros2" ;;
    robot) services="camera perception tracker reid follower"; router=robot-router.json5; users="$services monitor base-station ros2" ;;
    base-station) services="trainer"; router=base-station-router.json5; users="trainer monitor" ;;
    *) echo "install.sh: unknown role '$role' (all-in-one, robot or base-station)" >&2; exit 2 ;;
esac
say() { printf '[install] %s\n' "$*" >&2; }
keep() { # keep SRC DST: copy unless DST exists
    if [ -e "$2" ]; then say "kept $2"; else install -D -m "${3:-0644}" "$1" "$2"; fi
}

umask 022
install -d "$dest/usr/local/bin" "$dest/etc/rpf/zenoh" "$dest/etc/rpf/keys" "$dest/etc/systemd/system" "$dest/usr/local/share/rpf/deploy"
install -d -m 0700 "$dest/etc/rpf/tls"
install -m 0755 "$bin/rpf" "$dest/usr/local/bin/rpf"
for s in $services; do
    [ -x "$bin/rpf-$s" ] || { echo "install.sh: $bin/rpf-$s not built (cargo build --release --workspace)" >&2; exit 1; }
    install -m 0755 "$bin/rpf-$s" "$dest/usr/local/bin/rpf-$s"
    install -m 0644 "$root/deploy/systemd/rpf-$s.service" "$dest/etc/systemd/system/rpf-$s.service"
done
install -m 0644 "$root/deploy/systemd/rpf-router.service" "$root/deploy/systemd/rpf.target" "$dest/etc/systemd/system/"
install -m 0644 "$root/deploy/README.md" "$dest/usr/local/share/rpf/deploy/README.md"

# Configs: the service config with this host's model paths, state dirs (each unit's
# StateDirectory=) and weights keys.
tmp=$(mktemp)
sed -e "s#\.\./shared/models#$models#g" -e 's#^source = "\.\./shared/[^"]*"#source = "/dev/video0"       #' \
    -e 's#state_dir = "\.rpf/state/\([a-z]*\)"#state_dir = "/var/lib/rpf-\1"#' "$root/configs/rpf.toml" > "$tmp"
[ "$role" = base-station ] && sed -i 's/^nice = 10 /nice = 0  /' "$tmp"
# Weights are signed by the trainer and checked by reid (issue #17): the trainer gets its private key
# as a systemd credential, reid the public key.
case $role in
    all-in-one|base-station) sed -i 's#^weights_signing_key = ""#weights_signing_key = "/run/credentials/rpf-trainer.service/weights-signing.pem"#' "$tmp" ;;
esac
case $role in
    all-in-one|robot) sed -i 's#^weights_verify_key = ""#weights_verify_key = "/etc/rpf/keys/weights-verify.pem"#' "$tmp" ;;
esac
keep "$tmp" "$dest/etc/rpf/rpf.toml"
rm -f "$tmp"
keep "$root/deploy/zenoh/$router" "$dest/etc/rpf/zenoh/router.json5"
keep "$root/configs/zenoh/client.json5" "$dest/etc/rpf/zenoh/client.json5"
envf=$(mktemp)
printf 'RPF_ROBOT=%s\nRPF_CONFIG=/etc/rpf/rpf.toml\nRPF_ZENOH_CONFIG=/etc/rpf/zenoh/client.json5\n' "$robot" > "$envf"
keep "$envf" "$dest/etc/rpf/rpf.env"
rm -f "$envf"
bash "$root/deploy/make-users.sh" "$dest/etc/rpf" $users >/dev/null
# The trainer's host makes the weights key and keeps its private half; the robot gets the public half.
case $role in
    all-in-one|base-station) bash "$root/deploy/make-weights-key.sh" "$dest/etc/rpf/keys" >/dev/null ;;
esac
# The base station's login to the robot, 0600 from creation: fill in the password.
if [ "$role" = base-station ] && [ ! -e "$dest/etc/rpf/router.env" ]; then
    (umask 077 && printf 'RPF_ZENOH_USER=base-station\nRPF_ZENOH_PASSWORD=\n' > "$dest/etc/rpf/router.env")
fi

# Libraries the binaries were linked against (libtorch, via their runpath).
if command -v ldd >/dev/null && ldd "$dest/usr/local/bin/rpf" | grep -q "not found"; then
    say "warning: missing libraries for rpf: $(ldd "$dest/usr/local/bin/rpf" | grep 'not found' | tr -s ' ' | tr '\n' ';')"
fi

cat >&2 <<NEXT
[install] $role installed${dest:+ under $dest}: $(echo rpf-router $services | sed 's/ \([a-z]\)/ rpf-\1/g')
Next, on this host:
  - copy ca.pem and this router's certificate and key (deploy/tls/make-certs.sh, made elsewhere) to /etc/rpf/tls/ (mode 0600; never ca.key)
$( [ "$role" = base-station ] && echo "  - put ROBOT_HOST in /etc/rpf/zenoh/router.json5, and the robot's base-station password in /etc/rpf/router.env
      (RPF_ZENOH_PASSWORD=<the base-station line of the robot's /etc/rpf/zenoh-users.txt>)
  - give the robot /etc/rpf/keys/weights-verify.pem (the public key its reid checks weights with)" )
$( [ "$role" = robot ] && echo "  - give the base station the base-station line of /etc/rpf/zenoh-users.txt, for its /etc/rpf/router.env
  - copy the base station's /etc/rpf/keys/weights-verify.pem to /etc/rpf/keys/ (reid does not start without it)" )
  - systemctl daemon-reload && systemctl enable --now rpf-router $(echo $services | sed 's/\([a-z]*\)/rpf-\1/g') rpf.target
NEXT
