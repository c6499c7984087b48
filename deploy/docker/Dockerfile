# syntax=docker/dockerfile:1
# rgbd-server, rgbd-worker and rgbd in one image, built from the repository root:
#   docker build -f deploy/docker/Dockerfile -t rgbd:latest .
#   docker run -d -p 50051:50051 -p 8080:8080 -v rgbd-data:/var/lib/rgbd rgbd:latest
#   docker run --rm -e RGBD_SERVER=HOST:50051 -e RGBD_TOKEN=... rgbd:latest rgbd-worker
# Stage 1 builds on Debian 12 with the project's own dependency script; stage 2 is Debian 12
# slim with only the shared libraries the three programs load (found with ldd and dpkg -S in
# stage 1), running as an unprivileged user (uid 10001) with the data under /var/lib/rgbd
# (/scratch: a worker's job folder; /tokens: where compose's init leaves the worker token).

FROM debian:12 AS build
WORKDIR /src
COPY deploy/install-deps.sh deploy/install-deps.sh
RUN bash deploy/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
# npm (installed by install-deps.sh) fetches the pinned three.js for the viewer at configure time;
# without network the build still succeeds and /viewer answers 503.
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRGBD_BUILD_TESTS=OFF \
      -DRGBD_BUILD_BENCHMARKS=OFF \
 && cmake --build /build --target rgbd rgbd-server rgbd-worker \
 && install -D -m 0755 -t /out/usr/local/bin /build/bin/rgbd /build/bin/rgbd-server /build/bin/rgbd-worker
# The Debian packages that own the libraries the programs link (merged /usr: try both paths).
RUN for lib in $(ldd /out/usr/local/bin/* | awk '/=> \// {print $3}' | sort -u); do \
      owner=$(dpkg -S "$lib" 2>/dev/null || dpkg -S "$(realpath "$lib")" 2>/dev/null \
              || dpkg -S "/usr$lib" 2>/dev/null || true); \
      [ -n "$owner" ] && echo "${owner%%:*}"; \
    done | sort -u > /out/runtime-packages.txt \
 && cat /out/runtime-packages.txt

FROM debian:12-slim AS runtime
COPY --from=build /out/runtime-packages.txt /tmp/runtime-packages.txt
# curl: the compose health check (GET /healthz); ca-certificates: TLS to a server by name.
RUN apt-get update \
 && xargs -a /tmp/runtime-packages.txt apt-get install -y --no-install-recommends curl ca-certificates \
 && rm -rf /var/lib/apt/lists/* /tmp/runtime-packages.txt \
 && groupadd --system --gid 10001 rgbd \
 && useradd --system --uid 10001 --gid rgbd --home-dir /var/lib/rgbd --shell /usr/sbin/nologin rgbd \
 && install -d -o rgbd -g rgbd -m 0750 /var/lib/rgbd /scratch /tokens
COPY --from=build /out/usr/local/bin/ /usr/local/bin/
COPY deploy/config/server.json /etc/rgbd/server.json
USER 10001:10001
WORKDIR /var/lib/rgbd
VOLUME ["/var/lib/rgbd"]
# 50051: gRPC (rgbd.v1, grpc.health.v1, reflection); 8080: HTTP (/healthz, /readyz, /metrics, /v1, /viewer).
EXPOSE 50051 8080
CMD ["rgbd-server", "--data", "/var/lib/rgbd", "--listen", "0.0.0.0:50051", "--http", "0.0.0.0:8080", \
     "--workers", "0", "--config", "/etc/rgbd/server.json"]
