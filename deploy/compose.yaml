# One deltavold node. `docker compose -f deploy/compose.yaml up -d --build`
# TLS and tokens are on (the image's defaults): before `up`, make the certificate and the tokens
#   scripts/make-dev-certs.sh deploy/secrets/tls localhost       (or your PKI's server.crt/.key)
#   scripts/new-token.sh station-1 submit deploy/secrets/tokens   (prints the client's token)
#   chown -R 10001 deploy/secrets                                 (the container's user)
# and connect with `deltavol ... --ca-file deploy/secrets/tls/ca.crt --token ...`.
services:
  deltavold:
    build:
      context: ..
      dockerfile: Dockerfile
    image: deltavol/deltavold:0.1.0
    restart: unless-stopped
    ports:
      - "50051:50051"
    environment:
      DELTAVOL_WORKERS: "1"
      DELTAVOL_LOG_LEVEL: "info"
    volumes:
      - deltavol-data:/var/lib/deltavol
      - ./secrets/tls:/etc/deltavol/tls:ro
      - ./secrets/tokens:/etc/deltavol/tokens:ro
    stop_signal: SIGTERM
    stop_grace_period: 45s
volumes:
  deltavol-data:
