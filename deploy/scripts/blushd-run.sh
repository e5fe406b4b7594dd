#!/bin/sh
# blushd-run.sh — starts blushd from environment variables: the entrypoint
# of the container image (deploy/Dockerfile), used as is by Kubernetes (a
# ConfigMap and a Secret fill the variables) and by the CI test
# tests/integration/test_deploy_haproxy.sh, so all three start the server
# the same way. systemd reads the same variables from blushd.conf directly
# (deploy/systemd/blushd.service).
#
#   BLUSHD_BIN       the program                   (default: blushd on PATH)
#   BLUSHD_SUBJECTS  folder of subject files       (default /var/lib/blush/subjects)
#   BLUSHD_LISTEN    protocol address              (default 0.0.0.0:7421)
#   BLUSHD_METRICS   /metrics and /healthz address (default 0.0.0.0:9100)
#   BLUSHD_TOKENS    tokens file (ROLE TOKEN [NAME] a line); required when
#                    BLUSHD_LISTEN is not a loopback address
#   BLUSHD_NAME      server name in WELCOME        (default: the host name)
#   BLUSHD_LIMITS    more options, split on blanks, e.g.
#                    "--max-connections 512 --max-fps 30" (blushd --help)
#
# Extra arguments are passed on to blushd after these. exec: blushd becomes
# this process, so SIGTERM from the runtime reaches it directly and its exit
# status is the container's.
set -eu

bin=${BLUSHD_BIN:-blushd}
subjects=${BLUSHD_SUBJECTS:-/var/lib/blush/subjects}
listen=${BLUSHD_LISTEN:-0.0.0.0:7421}
metrics=${BLUSHD_METRICS:-0.0.0.0:9100}
name=${BLUSHD_NAME:-$(hostname 2>/dev/null || echo blushd)}

if [ ! -d "$subjects" ]; then
    echo "blushd-run: subjects folder $subjects does not exist (mount the shared volume there)" >&2
    exit 1
fi

set -- --subjects "$subjects" --listen "$listen" --metrics "$metrics" --name "$name" "$@"
if [ -n "${BLUSHD_TOKENS:-}" ]; then
    if [ ! -r "$BLUSHD_TOKENS" ]; then
        echo "blushd-run: tokens file $BLUSHD_TOKENS is not readable" >&2
        exit 1
    fi
    set -- "$@" --tokens "$BLUSHD_TOKENS"
fi
# Word splitting of BLUSHD_LIMITS is intended: it is a list of options. No
# globbing, so a stray * cannot expand to file names.
set -f
# shellcheck disable=SC2086
exec "$bin" "$@" ${BLUSHD_LIMITS:-}
