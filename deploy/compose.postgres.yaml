# Two deltavold replicas on one PostgreSQL, sharing one blob volume (docs/scale-out.md):
#   docker compose -f deploy/compose.postgres.yaml up -d --build
# Replica 1 serves on localhost:50051, replica 2 on localhost:50052; either takes any job.
# TLS and tokens are on (the image's defaults): before `up`, make the certificate and the tokens
#   scripts/make-dev-certs.sh deploy/secrets/tls localhost       (or your PKI's server.crt/.key)
#   scripts/new-token.sh station-1 submit deploy/secrets/tokens   (prints the client's token)
#   chown -R 10001 deploy/secrets                                 (the container's user)
# and connect with `deltavol ... --ca-file deploy/secrets/tls/ca.crt --token ...`.
x-deltavold: &deltavold
  build:
    context: ..
    dockerfile: Dockerfile
  image: deltavol/deltavold:0.1.0
  restart: unless-stopped
  environment: &env
    DELTAVOL_STORE: postgresql://deltavol:deltavol@postgres:5432/deltavol
    DELTAVOL_WORKERS: "1"
    DELTAVOL_LEASE: "30"
    DELTAVOL_LOG_LEVEL: "info"
  volumes:
    - deltavol-blobs:/var/lib/deltavol
    - ./secrets/tls:/etc/deltavol/tls:ro
    - ./secrets/tokens:/etc/deltavol/tokens:ro
  depends_on:
    postgres:
      condition: service_healthy
  stop_signal: SIGTERM
  stop_grace_period: 45s
services:
  postgres:
    image: postgres:15-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_USER: deltavol
      POSTGRES_PASSWORD: deltavol
      POSTGRES_DB: deltavol
    volumes:
      - deltavol-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "deltavol", "-d", "deltavol"]
      interval: 2s
      timeout: 3s
      retries: 30
  deltavold-1:
    <<: *deltavold
    ports:
      - "50051:50051"
  deltavold-2:
    <<: *deltavold
    ports:
      - "50052:50051"
volumes:
  deltavol-blobs:
  deltavol-pg:
