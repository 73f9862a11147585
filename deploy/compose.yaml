# One deltavold node. `docker compose -f deploy/compose.yaml up -d --build`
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
    stop_signal: SIGTERM
    stop_grace_period: 45s
volumes:
  deltavol-data:
