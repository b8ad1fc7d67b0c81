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
# are made once with deploy/tls/make-certs.sh and copied to /etc/rpf/tls/ of each host.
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

install -d "$dest/usr/local/bin" "$dest/etc/rpf/zenoh" "$dest/etc/rpf/tls" "$dest/etc/systemd/system" "$dest/var/lib/rpf" "$dest/usr/local/share/rpf/deploy"
install -m 0755 "$bin/rpf" "$dest/usr/local/bin/rpf"
for s in $services; do
    [ -x "$bin/rpf-$s" ] || { echo "install.sh: $bin/rpf-$s not built (cargo build --release --workspace)" >&2; exit 1; }
    install -m 0755 "$bin/rpf-$s" "$dest/usr/local/bin/rpf-$s"
    install -m 0644 "$root/deploy/systemd/rpf-$s.service" "$dest/etc/systemd/system/rpf-$s.service"
done
install -m 0644 "$root/deploy/systemd/rpf-router.service" "$root/deploy/systemd/rpf.target" "$dest/etc/systemd/system/"
install -m 0644 "$root/deploy/README.md" "$dest/usr/local/share/rpf/deploy/README.md"

# Configs: the service config with this host's model paths and state dirs.
tmp=$(mktemp)
sed -e "s#\.\./shared/models#$models#g" -e 's#^source = "\.\./shared/[^"]*"#source = "/dev/video0"       #' -e 's#state_dir = "\.rpf/state/#state_dir = "/var/lib/rpf/state/#' "$root/configs/rpf.toml" > "$tmp"
[ "$role" = base-station ] && sed -i 's/^nice = 10 /nice = 0  /' "$tmp"
keep "$tmp" "$dest/etc/rpf/rpf.toml"
rm -f "$tmp"
keep "$root/deploy/zenoh/$router" "$dest/etc/rpf/zenoh/router.json5"
keep "$root/configs/zenoh/client.json5" "$dest/etc/rpf/zenoh/client.json5"
envf=$(mktemp)
printf 'RPF_ROBOT=%s\nRPF_CONFIG=/etc/rpf/rpf.toml\nRPF_ZENOH_CONFIG=/etc/rpf/zenoh/client.json5\n' "$robot" > "$envf"
keep "$envf" "$dest/etc/rpf/rpf.env"
rm -f "$envf"
bash "$root/deploy/make-users.sh" "$dest/etc/rpf" $users >/dev/null
chmod 0600 "$dest/etc/rpf/zenoh-users.txt"

# Libraries the binaries were linked against (libtorch, via their runpath).
if command -v ldd >/dev/null && ldd "$dest/usr/local/bin/rpf" | grep -q "not found"; then
    say "warning: missing libraries for rpf: $(ldd "$dest/usr/local/bin/rpf" | grep 'not found' | tr -s ' ' | tr '\n' ';')"
fi

cat >&2 <<NEXT
[install] $role installed${dest:+ under $dest}: $(echo rpf-router $services | sed 's/ \([a-z]\)/ rpf-\1/g')
Next, on this host:
  - useradd --system --home /var/lib/rpf rpf && chown -R rpf:rpf /var/lib/rpf /etc/rpf
  - copy ca.pem and this router's certificate and key (deploy/tls/make-certs.sh) to /etc/rpf/tls/
$( [ "$role" = base-station ] && echo "  - put ROBOT_HOST in /etc/rpf/zenoh/router.json5, and the robot's base-station password in /etc/rpf/router.env:
      RPF_ZENOH_USER=base-station
      RPF_ZENOH_PASSWORD=<the base-station line of the robot's /etc/rpf/zenoh-users.txt>" )
$( [ "$role" = robot ] && echo "  - give the base station the base-station line of /etc/rpf/zenoh-users.txt, for its /etc/rpf/router.env" )
  - systemctl daemon-reload && systemctl enable --now rpf-router $(echo $services | sed 's/\([a-z]*\)/rpf-\1/g') rpf.target
NEXT
