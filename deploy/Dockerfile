# lfd-server container image.
#
#   docker build -f deploy/Dockerfile -t lfd-server .          (from the repository root)
#   podman build --format docker -f deploy/Dockerfile -t lfd-server .
#
# Stage "build" compiles the server (profile "container": release without LTO); the last stage (the default target)
# is a slim Debian with just the binary, run as a non-root user. The stage
# "sawyer-bridge" (`--target sawyer-bridge`) builds the robot bridge instead; it is
# skipped when building the default target.
# Plain Dockerfile syntax plus BuildKit cache mounts, which docker (BuildKit) and
# podman/buildah both understand.

ARG RUST_IMAGE=docker.io/library/rust:1.95-slim-bookworm
ARG RUNTIME_IMAGE=docker.io/library/debian:bookworm-slim

# ---- build: the workspace, only the lfd-server binary -----------------------------
FROM ${RUST_IMAGE} AS build
# "container" = release without LTO (root Cargo.toml), for build time; pass
# --build-arg CARGO_PROFILE=release for the fully optimised (thin-LTO) binary.
ARG CARGO_PROFILE=container
WORKDIR /src
COPY . .
# The cache mounts keep downloaded crates and compiled dependencies between builds on
# one machine; the binary is copied out of the cached target dir into the layer.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --profile "${CARGO_PROFILE}" --locked -p lfd-service --bin lfd-server \
 && install -D -m 0755 "target/${CARGO_PROFILE}/lfd-server" /out/lfd-server

# ---- bridge build (only for --target sawyer-bridge) --------------------------------
FROM ${RUST_IMAGE} AS bridge-build
ARG CARGO_PROFILE=container
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --profile "${CARGO_PROFILE}" --locked -p sawyer-bridge --bin sawyer-bridge \
 && install -D -m 0755 "target/${CARGO_PROFILE}/sawyer-bridge" /out/sawyer-bridge

# ---- sawyer-bridge runtime (optional) ---------------------------------------------
FROM ${RUNTIME_IMAGE} AS sawyer-bridge
RUN groupadd --system --gid 10001 lfd \
 && useradd --system --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
      --shell /usr/sbin/nologin lfd
COPY --from=bridge-build /out/sawyer-bridge /usr/local/bin/sawyer-bridge
USER 10001:10001
ENTRYPOINT ["/usr/local/bin/sawyer-bridge"]
CMD ["--help"]

# ---- lfd-server runtime (default target) ------------------------------------------
FROM ${RUNTIME_IMAGE} AS lfd-server
LABEL org.opencontainers.image.title="lfd-server" \
      org.opencontainers.image.description="gRPC service that learns reaching skills from demonstrations (GMM/GMR) and reproduces them around obstacles" \
      org.opencontainers.image.licenses="Apache-2.0"
# Fixed numeric ids, so Kubernetes can check runAsNonRoot and set fsGroup.
RUN groupadd --system --gid 10001 lfd \
 && useradd --system --uid 10001 --gid 10001 --no-create-home --home-dir /var/lib/lfd \
      --shell /usr/sbin/nologin lfd \
 && mkdir -p /var/lib/lfd \
 && chown 10001:10001 /var/lib/lfd \
 && chmod 0750 /var/lib/lfd
COPY --from=build /out/lfd-server /usr/local/bin/lfd-server
# The embedded store's page cache (64 MiB, the server's default): the
# server's memory levels off at about this plus ~50 MiB of its own.
ENV LFD_LISTEN=0.0.0.0:50051 \
    LFD_STORE=/var/lib/lfd/skills.redb \
    LFD_STORE_CACHE_BYTES=67108864 \
    RUST_LOG=info
VOLUME ["/var/lib/lfd"]
WORKDIR /var/lib/lfd
USER 10001:10001
# gRPC; Prometheus metrics when LFD_METRICS_LISTEN=0.0.0.0:9464 is set
EXPOSE 50051 9464
# gRPC health (grpc.health.v1) on the address the server listens on; 0.0.0.0 means
# "this host" when dialled. With TLS on (LFD_TLS_CERT/LFD_TLS_KEY), set
# LFD_HEALTH_TLS_CA (and for mTLS LFD_HEALTH_TLS_CLIENT_CERT/_KEY): the same command
# then checks over TLS. (podman keeps HEALTHCHECK only with --format docker.)
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD ["/bin/sh", "-c", "exec /usr/local/bin/lfd-server health --addr \"$LFD_LISTEN\""]
# lfd-server runs as PID 1 and shuts down cleanly on SIGTERM (and SIGINT).
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/lfd-server"]
