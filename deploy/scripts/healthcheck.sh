#!/bin/bash
# healthcheck.sh [HOST:PORT] — exits 0 when blushd's /healthz answers 200.
# The container image's HEALTHCHECK; it needs only bash (its /dev/tcp), so
# the image carries no curl. Default address: BLUSHD_METRICS with a
# wildcard host replaced by loopback, else 127.0.0.1:9100.
set -u
addr=${1:-${BLUSHD_METRICS:-127.0.0.1:9100}}
host=${addr%:*}
port=${addr##*:}
case "$host" in "" | 0.0.0.0 | "[::]" | "::") host=127.0.0.1 ;; esac
exec 3<>"/dev/tcp/$host/$port" || exit 1
printf 'GET /healthz HTTP/1.0\r\nHost: %s\r\n\r\n' "$host" >&3
IFS= read -r -t 2 status <&3 || exit 1
case "$status" in
"HTTP/1."?" 200 "*) exit 0 ;;
*) echo "healthcheck: $status" >&2; exit 1 ;;
esac
