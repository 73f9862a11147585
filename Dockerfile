# deltavold on Debian 12: build with the -dev packages, run on the slim image with only the
# runtime libraries. The package names are those of scripts/install-deps.sh.
FROM debian:12 AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
      g++ cmake ninja-build \
      libembree-dev libtbb-dev libeigen3-dev libspdlog-dev libnanoflann-dev \
      libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc libsqlite3-dev libssl-dev \
      libpq-dev lib3mf-dev libpng-dev prometheus-cpp-dev libcivetweb-dev civetweb libcli11-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY CMakeLists.txt ./
COPY engine engine
COPY proto proto
COPY server server
COPY client client
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DDELTAVOL_BUILD_TESTS=OFF -DDELTAVOL_BUILD_BENCH=OFF \
    && cmake --build build --parallel \
    && cmake --install build --prefix /opt/deltavol

FROM debian:12-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
      libembree3-3 libtbb12 libspdlog1.10 libfmt9 libgrpc++1.51 libgrpc29 libprotobuf32 \
      libsqlite3-0 libssl3 libpq5 lib3mf1 libpng16-16 libprometheus-cpp-pull1.0 libcivetweb1 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home /var/lib/deltavol --shell /usr/sbin/nologin deltavol \
    && mkdir -p /var/lib/deltavol && chown deltavol:deltavol /var/lib/deltavol
COPY --from=build /opt/deltavol/bin/deltavold /opt/deltavol/bin/deltavol /usr/local/bin/
USER deltavol
VOLUME ["/var/lib/deltavol"]
EXPOSE 50051
# TLS and tokens on (docs/security.md): mount the certificate, its key and the token file there
# (readable by uid 10001), or set DELTAVOL_ALLOW_INSECURE=1 for a trusted network only.
ENV DELTAVOL_LISTEN=0.0.0.0:50051 DELTAVOL_DATA_DIR=/var/lib/deltavol \
    DELTAVOL_TLS_CERT=/etc/deltavol/tls/server.crt DELTAVOL_TLS_KEY=/etc/deltavol/tls/server.key \
    DELTAVOL_TOKEN_FILE=/etc/deltavol/tokens DELTAVOL_HEALTH_LISTEN=127.0.0.1:50052
# Health through the gRPC health service (grpc.health.v1) on the container's own plaintext
# health port, with the client in the image.
HEALTHCHECK --interval=15s --timeout=5s --start-period=5s --retries=3 \
  CMD ["deltavol", "health", "--server", "127.0.0.1:50052", "--deadline", "4"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["deltavold"]
