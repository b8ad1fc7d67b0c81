#!/usr/bin/env bash
# Makes the certificates for the TLS link between the robot's and the base
# station's zenoh routers: a private CA and one certificate per router, each
# usable as server and as client (the link is mutual TLS).
#
#   deploy/tls/make-certs.sh OUT_DIR [ROBOT_NAME_OR_IP ...]
#
# Writes OUT_DIR/{ca.pem, ca.key, robot.pem, robot.key, base-station.pem, base-station.key}.
# The robot certificate names localhost, 127.0.0.1 and every ROBOT_NAME_OR_IP
# given (the address in the base station's `connect` endpoint must be one of
# them). Common names are what the routers' access control matches:
# rpf-robot and rpf-base-station. Keep ca.key offline; copy ca.pem and a
# router's own .pem/.key to /etc/rpf/tls/ on that host (mode 0600 for the key).
set -euo pipefail
out=${1:?usage: make-certs.sh OUT_DIR [ROBOT_NAME_OR_IP ...]}
shift
days=${RPF_CERT_DAYS:-825}
command -v openssl >/dev/null || { echo "make-certs.sh: openssl not found (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$out"
umask 077

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [ ! -f "$out/ca.pem" ]; then
    key "$out/ca.key"
    openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=rpf-ca" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$out/ca.pem"
fi

# leaf NAME CN SAN
leaf() {
    local name=$1 cn=$2 san=$3
    key "$out/$name.key"
    openssl req -new -key "$out/$name.key" -subj "/CN=$cn" -out "$out/$name.csr"
    printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' "$san" > "$out/$name.ext"
    openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
        -days "$days" -sha256 -extfile "$out/$name.ext" -out "$out/$name.pem" 2>/dev/null
    rm -f "$out/$name.csr" "$out/$name.ext"
}

san="DNS:localhost,IP:127.0.0.1"
for h in "$@"; do
    if [[ $h =~ ^[0-9.]+$ || $h == *:* ]]; then san="$san,IP:$h"; else san="$san,DNS:$h"; fi
done
leaf robot rpf-robot "$san"
leaf base-station rpf-base-station "DNS:localhost,IP:127.0.0.1"
chmod 0644 "$out"/*.pem
echo "certificates in $out: ca.pem, robot.{pem,key} (rpf-robot; $san), base-station.{pem,key} (rpf-base-station)"
