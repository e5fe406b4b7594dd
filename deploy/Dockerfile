# blushd container image: Debian 12, multi-stage, non-root.
#
#   docker build -f deploy/Dockerfile -t blush/blushd .               (repo root as context)
#   docker build -f deploy/Dockerfile --target haproxy -t blush/haproxy .
#
# Built and checked with podman, not Docker (no Docker engine here):
# deploy/scripts/check-image.sh builds it from a debootstrap base and runs
# the image's programs in its root (docs/DEPLOY.md, "Checking the image").
# Last image check: PASS on 2026-12-25 at commit 1c9390d (check-image.sh,
# 2-core Debian 12; that day's first run, at ce9ec43, began on the machine
# without podman, installed it and passed too).
#
# Stages
#   build    the README's own install script (scripts/install-deps.sh)
#            and a Release build of blushd, blush and blush-client; then
#            deploy/scripts/runtime-packages.sh lists the Debian packages
#            that hold the libraries those programs load.
#   runtime  (default) a slim Debian 12 with exactly those packages, the
#            three programs, the entrypoint and the health check; runs as
#            an unprivileged user.
#   haproxy  Debian 12's haproxy package (the version CI tests) with
#            deploy/haproxy/haproxy.cfg, for deploy/docker-compose.yml.

ARG DEBIAN_IMAGE=debian:12-slim

# ---------------------------------------------------------------- build
FROM ${DEBIAN_IMAGE} AS build
ENV DEBIAN_FRONTEND=noninteractive
# The install script first, alone, so its layer is cached across source
# changes.
COPY scripts/install-deps.sh /tmp/install-deps.sh
RUN bash /tmp/install-deps.sh && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cmake -S . -B /build -DCMAKE_BUILD_TYPE=Release -DBLUSH_WERROR=ON \
 && cmake --build /build -j"$(nproc)" --target blushd blush blush-client \
 && cmake --install /build --prefix /opt/blush \
 && sh deploy/scripts/runtime-packages.sh /build/bin/blushd /build/bin/blush /build/bin/blush-client \
      > /build/runtime-packages.txt \
 && echo "runtime packages:" && cat /build/runtime-packages.txt

# -------------------------------------------------------------- runtime
FROM ${DEBIAN_IMAGE} AS runtime
ENV DEBIAN_FRONTEND=noninteractive
COPY --from=build /build/runtime-packages.txt /tmp/runtime-packages.txt
# Only the shared libraries of the build above: no -dev package, no
# compiler, no curl (the health check uses bash's /dev/tcp).
RUN apt-get update -qq \
 && xargs -a /tmp/runtime-packages.txt apt-get install -y -qq --no-install-recommends \
 && rm -rf /var/lib/apt/lists/* /tmp/runtime-packages.txt
# A fixed numeric uid/gid so a shared volume's ownership is predictable
# across replicas and hosts; no login shell, no home beyond the data dir.
RUN groupadd --system --gid 10001 blush \
 && useradd --system --uid 10001 --gid blush --home-dir /var/lib/blush --no-create-home \
      --shell /usr/sbin/nologin blush \
 && mkdir -p /var/lib/blush/subjects /etc/blush \
 && chown -R blush:blush /var/lib/blush
# The installed tree: programs in /usr/local/bin, their data (spectra,
# face mesh, web viewer) in /usr/local/share/blush, found beside them
# (docs/FILES.md "Data files"), not under the build stage's /src.
COPY --from=build /opt/blush/ /usr/local/
COPY deploy/scripts/blushd-run.sh /usr/local/bin/blushd-run
COPY deploy/scripts/healthcheck.sh /usr/local/bin/blushd-healthcheck
RUN chmod 0755 /usr/local/bin/blushd-run /usr/local/bin/blushd-healthcheck
USER 10001:10001
ENV BLUSHD_SUBJECTS=/var/lib/blush/subjects \
    BLUSHD_LISTEN=0.0.0.0:7421 \
    BLUSHD_METRICS=0.0.0.0:9100
# The subjects are shared by every replica: mount one volume here.
VOLUME ["/var/lib/blush/subjects"]
EXPOSE 7421 9100
HEALTHCHECK --interval=5s --timeout=3s --start-period=10s --retries=3 CMD ["/usr/local/bin/blushd-healthcheck"]
# blushd shuts down cleanly on SIGTERM (stops accepting, flushes, closes,
# exits 0); the runtime's default 10 s grace is ample.
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/blushd-run"]

# -------------------------------------------------------------- haproxy
FROM ${DEBIAN_IMAGE} AS haproxy
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends haproxy \
 && rm -rf /var/lib/apt/lists/*
COPY deploy/haproxy/haproxy.cfg /etc/haproxy/haproxy.cfg
# The Debian package's unprivileged user; ports above 1024 need no capability.
USER haproxy
EXPOSE 7421 7443 8404
STOPSIGNAL SIGUSR1
# -W master-worker, -db foreground with logs to stdout; SIGUSR1 is
# HAProxy's soft stop (finish the sessions in flight, then exit).
CMD ["haproxy", "-W", "-db", "-f", "/etc/haproxy/haproxy.cfg"]
