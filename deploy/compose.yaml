# lfd: the skill server, optionally the Sawyer bridge and a PostgreSQL-backed fleet.
#
#   docker compose -p lfd -f deploy/compose.yaml up -d                  # server, embedded store
#   docker compose -p lfd -f deploy/compose.yaml --profile fleet up -d  # + postgres + 2 servers
#   docker compose -p lfd -f deploy/compose.yaml --profile robot run --rm sawyer-bridge \
#       --skill NAME --urdf /robot/sawyer.urdf --dry-run --json     # the bridge, one-shot
#
# (docker-compose 1.29 and podman-compose read the same file.) Ports are published on
# 127.0.0.1 only; change the host part to expose a server beyond this machine.

x-server: &server
  image: localhost/lfd-server:latest
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  stop_signal: SIGTERM
  stop_grace_period: 15s
  restart: unless-stopped
  # health: the image's HEALTHCHECK (`lfd-server health`, gRPC grpc.health.v1)

services:
  # The server with its embedded (redb) store in a named volume.
  lfd-server:
    <<: *server
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    environment:
      LFD_LISTEN: 0.0.0.0:50051
      LFD_STORE: /var/lib/lfd/skills.redb
      # the embedded store's page cache, bytes (64 MiB, the default)
      LFD_STORE_CACHE_BYTES: "67108864"
      # Prometheus text format at http://HOST:9464/metrics
      LFD_METRICS_LISTEN: 0.0.0.0:9464
      # traces: add LFD_OTLP_ENDPOINT: http://COLLECTOR:4317 (OTLP/gRPC)
      RUST_LOG: ${RUST_LOG:-info}
    ports:
      - "127.0.0.1:${LFD_PORT:-50051}:50051"
      - "127.0.0.1:${LFD_METRICS_PORT:-9464}:9464"
    volumes:
      - lfd-data:/var/lib/lfd

  # Sawyer bridge (profile "robot"): executes reproduced skills on the robot through the
  # ROS master at ROS_MASTER_URI. ROS 1 nodes are called back by the master and by the
  # driver, so the bridge uses the host's network; it reaches the server on the port
  # published above. ROS_IP / ROS_HOSTNAME must be an address the robot can reach.
  sawyer-bridge:
    profiles: [robot]
    image: localhost/sawyer-bridge:latest
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      target: sawyer-bridge
    network_mode: host
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    environment:
      ROS_MASTER_URI: ${ROS_MASTER_URI:-http://localhost:11311}
      ROS_IP: ${ROS_IP:-}
      ROS_HOSTNAME: ${ROS_HOSTNAME:-}
      RUST_LOG: ${RUST_LOG:-info}
    # the Sawyer URDF and obstacle files, read-only at /robot
    volumes:
      - ${SAWYER_FILES:-./robot}:/robot:ro
    # `run sawyer-bridge ARGS…` appends ARGS to the entrypoint below
    entrypoint: ["/usr/local/bin/sawyer-bridge", "--server", "http://127.0.0.1:${LFD_PORT:-50051}"]
    command: ["--help"]
    depends_on:
      - lfd-server

  # Shared store for a fleet of servers (profile "fleet").
  postgres:
    profiles: [fleet]
    image: docker.io/library/postgres:16-bookworm
    environment:
      POSTGRES_USER: lfd
      POSTGRES_DB: lfd
      # set LFD_PG_PASSWORD in the environment or an .env file for anything but a trial
      POSTGRES_PASSWORD: ${LFD_PG_PASSWORD:-lfd-change-me}
    volumes:
      - lfd-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U lfd -d lfd"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  # Two stateless servers sharing the PostgreSQL store (profile "fleet").
  lfd-fleet-1:
    <<: *server
    profiles: [fleet]
    environment: &fleet-env
      LFD_LISTEN: 0.0.0.0:50051
      # for a database with TLS add ?sslmode=verify-full&sslrootcert=/path/ca.pem
      LFD_STORE: postgres://lfd:${LFD_PG_PASSWORD:-lfd-change-me}@postgres:5432/lfd
      LFD_METRICS_LISTEN: 0.0.0.0:9464
      RUST_LOG: ${RUST_LOG:-info}
    ports:
      - "127.0.0.1:${LFD_FLEET_PORT_1:-50061}:50051"
      - "127.0.0.1:${LFD_FLEET_METRICS_PORT_1:-9465}:9464"
    depends_on:
      postgres:
        condition: service_healthy

  lfd-fleet-2:
    <<: *server
    profiles: [fleet]
    environment: *fleet-env
    ports:
      - "127.0.0.1:${LFD_FLEET_PORT_2:-50062}:50051"
      - "127.0.0.1:${LFD_FLEET_METRICS_PORT_2:-9466}:9464"
    depends_on:
      postgres:
        condition: service_healthy

volumes:
  lfd-data:
  lfd-pg:
