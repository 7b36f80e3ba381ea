#!/usr/bin/env bash
# A certificate authority and one certificate per swarm member, for mutual TLS (docs/deploy.md).
#
#   deploy/zenoh/gen_certs.sh OUT_DIR ROUTER_SAN MEMBER...
#   deploy/zenoh/gen_certs.sh tls DNS:mocap-pc.local tb3_1 tb3_2 tb3_3 tb3_4 leader mocap
#
# OUT_DIR/ca.pem and ca.key: the authority (keep ca.key off the robots);
# OUT_DIR/router.pem, router.key: the router's certificate, valid for ROUTER_SAN (the name or
# address the clients dial: DNS:host, IP:addr, or several joined by commas);
# OUT_DIR/MEMBER.pem, MEMBER.key: one client certificate per member, its common name the
# member's name, which deploy/zenoh/gen_acl.py turns into that member's access rules.
# Existing files are kept, so adding a robot later does not re-key the others.
set -euo pipefail

if [ "$#" -lt 3 ]; then
  sed -n '2,13p' "$0" >&2
  exit 2
fi
out=$1
router_san=$2
shift 2
days=${DAYS:-825}
mkdir -p "$out"
cd "$out"

key() {  # an EC P-256 key in PKCS#8, the form rustls (Zenoh's TLS) reads
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
  chmod 600 "$1"
}

if [ ! -f ca.pem ]; then
  key ca.key
  openssl req -x509 -new -key ca.key -sha256 -days "$days" -subj "/CN=swarm-ca" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" -out ca.pem
fi

sign() {  # name, extensions file
  local name=$1 ext=$2
  [ -f "$name.pem" ] && return 0
  key "$name.key"
  openssl req -new -key "$name.key" -subj "/CN=$name" -out "$name.csr"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -sha256 \
    -days "$days" -extfile "$ext" -out "$name.pem" 2>/dev/null
  rm -f "$name.csr"
}

ext=$(mktemp)
trap 'rm -f "$ext"' EXIT
printf '%s\n' "basicConstraints=CA:FALSE" "keyUsage=critical,digitalSignature" \
  "extendedKeyUsage=serverAuth" "subjectAltName=$router_san" >"$ext"
sign router "$ext"
for member in "$@"; do
  case $member in
    router | ca) echo "gen_certs: '$member' is reserved" >&2; exit 2 ;;
  esac
  printf '%s\n' "basicConstraints=CA:FALSE" "keyUsage=critical,digitalSignature" \
    "extendedKeyUsage=clientAuth" >"$ext"
  sign "$member" "$ext"
done
echo "certificates in $out: ca.pem router.pem $(printf '%s.pem ' "$@")"
