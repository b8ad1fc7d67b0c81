#!/usr/bin/env bash
# Makes the Ed25519 key pair the trainer signs its weights with (issue #17):
# reid applies only weights that carry this key's signature, so no other login,
# and no file dropped into reid's state directory, can hand it forged weights.
#
#   deploy/make-weights-key.sh OUT_DIR
#
# Writes OUT_DIR/weights-signing.pem (the private key, PKCS#8, mode 0600 from
# creation) and OUT_DIR/weights-verify.pem (the public key, 0644). Run it on the
# host the trainer runs on and leave the private key there: only the public key
# goes to the robot ([reid] weights_verify_key). An existing key is kept, so
# running it again changes nothing.
set -euo pipefail
out=${1:?usage: make-weights-key.sh OUT_DIR}
command -v openssl >/dev/null || { echo "make-weights-key.sh: openssl not found (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$out"
private="$out/weights-signing.pem"
public="$out/weights-verify.pem"
if [ ! -f "$private" ]; then
    (umask 077 && openssl genpkey -algorithm ed25519 -out "$private" 2>/dev/null)
fi
openssl pkey -in "$private" -pubout -out "$public.tmp" 2>/dev/null
chmod 0644 "$public.tmp"
mv "$public.tmp" "$public"
echo "weights key in $out: weights-signing.pem (the trainer's; keep it on this host), weights-verify.pem (reid's)"
