#!/usr/bin/env bash
# Makes the zenoh user/password credentials of one host: a random password per
# service user, the router's dictionary, and one environment file per service
# for its systemd unit (RPF_ZENOH_USER, RPF_ZENOH_PASSWORD).
#
#   deploy/make-users.sh OUT_DIR USER...
#
# e.g. on the robot:        make-users.sh /etc/rpf camera perception tracker reid trainer follower monitor
#      on the base station: make-users.sh /etc/rpf trainer monitor
# Writes OUT_DIR/zenoh-users.txt (user:password lines, what the router's
# transport/auth/usrpwd/dictionary_file reads) and OUT_DIR/credentials/<user>.env.
# An existing user keeps its password, so running it again only adds users.
set -euo pipefail
out=${1:?usage: make-users.sh OUT_DIR USER...}
shift
[ $# -gt 0 ] || { echo "make-users.sh: name at least one user" >&2; exit 1; }
umask 077
mkdir -p "$out/credentials"
dict="$out/zenoh-users.txt"
touch "$dict"
for user in "$@"; do
    [[ $user =~ ^[A-Za-z0-9_-]+$ ]] || { echo "make-users.sh: bad user name '$user'" >&2; exit 1; }
    if ! grep -q "^$user:" "$dict"; then
        pw=$(head -c 24 /dev/urandom | base64 | tr -d '/+=' | cut -c1-24)
        echo "$user:$pw" >> "$dict"
    fi
    pw=$(grep "^$user:" "$dict" | head -1 | cut -d: -f2-)
    printf 'RPF_ZENOH_USER=%s\nRPF_ZENOH_PASSWORD=%s\n' "$user" "$pw" > "$out/credentials/$user.env"
done
echo "users in $dict: $(cut -d: -f1 "$dict" | tr '\n' ' ')"
