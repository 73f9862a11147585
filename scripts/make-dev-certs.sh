#!/usr/bin/env bash
# A private CA with a server and a client certificate, for trying TLS and mTLS (deltavold
# --tls-cert/--tls-key/--tls-client-ca, deltavol --ca-file/--client-cert/--client-key) and for
# the tests. For production use your own PKI (docs/security.md).
#
#   scripts/make-dev-certs.sh DIR [NAME...]
#
# DIR gets ca.crt, server.crt, server.key, client.crt, client.key (keys 0600). The server
# certificate is valid for localhost, 127.0.0.1, ::1 and every NAME (a DNS name or an IP);
# the client certificate's common name is "station-1". EC P-256, 30 days.
set -euo pipefail
dir=${1:?usage: make-dev-certs.sh DIR [NAME...]}
shift
mkdir -p "$dir"
cd "$dir"
umask 077
san="DNS:localhost,IP:127.0.0.1,IP:::1"
for n in "$@"; do
  if [[ $n =~ ^[0-9.]+$ || $n == *:* ]]; then san+=",IP:$n"; else san+=",DNS:$n"; fi
done
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }
key ca.key
openssl req -x509 -new -key ca.key -sha256 -days 30 -subj "/CN=deltavol dev CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  -out ca.crt
issue() {  # name, subject, extensions
  key "$1.key"
  openssl req -new -key "$1.key" -subj "$2" -out "$1.csr"
  printf '%s\n' "$3" > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -sha256 -days 30 \
    -extfile "$1.ext" -out "$1.crt" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
issue server "/CN=deltavold" "subjectAltName=$san
extendedKeyUsage=serverAuth
keyUsage=critical,digitalSignature"
issue client "/CN=station-1" "extendedKeyUsage=clientAuth
keyUsage=critical,digitalSignature"
rm -f ca.srl
chmod 644 ca.crt server.crt client.crt
echo "wrote $(pwd)/{ca.crt,ca.key,server.crt,server.key,client.crt,client.key}"
