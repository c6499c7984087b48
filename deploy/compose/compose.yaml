# One server and two workers on one host (docker compose -f deploy/compose/compose.yaml up -d,
# from the repository root). The image is built from deploy/docker/Dockerfile. A one-shot
# `init` service creates the workers' token once, in the data volume's database, and leaves it
# in the `tokens` volume, from where the workers read it. Client tokens:
#   docker compose -f deploy/compose/compose.yaml exec server \
#     rgbd-server token create --data /var/lib/rgbd --name me --role client
name: rgbd

x-image: &image
  image: rgbd:latest

services:
  init:
    <<: *image
    build:
      context: ../..
      dockerfile: deploy/docker/Dockerfile
    command:
      - sh
      - -c
      - test -s /tokens/worker || rgbd-server token create --data /var/lib/rgbd --name compose-workers --role worker > /tokens/worker
    volumes:
      - data:/var/lib/rgbd
      - tokens:/tokens
    restart: "no"

  server:
    <<: *image
    command: ["rgbd-server", "--data", "/var/lib/rgbd", "--listen", "0.0.0.0:50051",
              "--http", "0.0.0.0:8080", "--workers", "0", "--config", "/etc/rgbd/server.json"]
    depends_on:
      init:
        condition: service_completed_successfully
    ports:
      - "50051:50051"
      - "8080:8080"
    volumes:
      - data:/var/lib/rgbd
      - ../config/server.json:/etc/rgbd/server.json:ro
      - type: tmpfs
        target: /tmp
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/readyz"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped
    read_only: true
    security_opt: ["no-new-privileges:true"]
    cap_drop: [ALL]

  worker:
    <<: *image
    command:
      - sh
      - -c
      - RGBD_TOKEN="$$(cat /tokens/worker)" exec rgbd-worker --server server:50051 --scratch /scratch --drain 20
    depends_on:
      server:
        condition: service_healthy
    deploy:
      replicas: 2
    volumes:
      - tokens:/tokens:ro
      - type: tmpfs
        target: /scratch
        tmpfs:
          mode: 01777
      - type: tmpfs
        target: /tmp
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped
    read_only: true
    security_opt: ["no-new-privileges:true"]
    cap_drop: [ALL]

volumes:
  data:
  tokens:
