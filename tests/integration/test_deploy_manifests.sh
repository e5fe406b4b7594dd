#!/usr/bin/env bash
# Static checks of deploy/ that need neither a Docker engine nor a cluster:
# the Kubernetes manifests, compose file, Dockerfile and blushd.conf
# (deploy/scripts/check-manifests.py, against this build's `blushd --help`),
# the HAProxy config (`haproxy -c`, plain and with its TLS frontend), the
# systemd unit (`systemd-analyze verify`, when systemd is installed), and
# the shell scripts' syntax. $1 = build bin dir, $2 = source root.
set -uo pipefail
BIN=$(cd "${1:?build bin dir}" && pwd) || { echo "FAIL: no bin dir $1" >&2; exit 1; }
SRC=${2:?source root}
fail() { echo "FAIL: $*" >&2; exit 1; }
[ -x "$BIN/blushd" ] || fail "$BIN/blushd is not built"
PY=
for p in /usr/bin/python3 python3; do
    if command -v "$p" >/dev/null && "$p" -c 'import yaml' 2>/dev/null; then PY=$p; break; fi
done
[ -n "$PY" ] || fail "python3 with PyYAML is needed (scripts/install-deps.sh installs python3-yaml)"
HAPROXY=$(command -v haproxy || echo /usr/sbin/haproxy)
[ -x "$HAPROXY" ] || fail "haproxy is not installed (scripts/install-deps.sh installs it)"
W=$(mktemp -d "${TMPDIR:-/tmp}/blush-manifests-XXXXXX")
trap 'rm -rf "$W"' EXIT

"$PY" "$SRC/deploy/scripts/check-manifests.py" "$SRC/deploy" "$BIN/blushd" || fail "deploy/ manifests"

# haproxy.cfg with its defaults (names resolve at run time), then with
# loopback servers and the TLS frontend on a throwaway certificate.
"$HAPROXY" -c -q -f "$SRC/deploy/haproxy/haproxy.cfg" || fail "haproxy -c (defaults)"
openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost \
    -keyout "$W/k.pem" -out "$W/c.pem" >/dev/null 2>&1 || fail "openssl req"
cat "$W/c.pem" "$W/k.pem" >"$W/tls.pem"
BLUSH_TLS_CERT=$W/tls.pem BLUSHD1_ADDR=127.0.0.1:1 BLUSHD2_ADDR=127.0.0.1:2 BLUSHD3_ADDR=127.0.0.1:3 \
    "$HAPROXY" -c -q -f "$SRC/deploy/haproxy/haproxy.cfg" || fail "haproxy -c (TLS frontend)"
# leastconn, for replicas on the bus (BLUSH_BALANCE).
BLUSH_BALANCE=leastconn "$HAPROXY" -c -q -f "$SRC/deploy/haproxy/haproxy.cfg" || fail "haproxy -c (leastconn)"
# A broken config must be refused, or the checks above prove nothing.
BLUSH_BALANCE=nonsense "$HAPROXY" -c -q -f "$SRC/deploy/haproxy/haproxy.cfg" 2>/dev/null &&
    fail "haproxy -c accepts a broken config (balance nonsense)"

if command -v systemd-analyze >/dev/null; then
    sed "s|/usr/local/bin/blushd|$BIN/blushd|" "$SRC/deploy/systemd/blushd.service" >"$W/blushd.service"
    out=$(systemd-analyze verify "$W/blushd.service" 2>&1) || fail "systemd-analyze verify: $out"
    [ -z "$out" ] || fail "systemd-analyze verify warns: $out"
    score=$(systemd-analyze security --offline=yes "$W/blushd.service" 2>/dev/null | sed -n 's/.*Overall exposure level for blushd.service: \([0-9.]*\).*/\1/p')
    [ -n "$score" ] && awk -v s="$score" 'BEGIN { exit !(s < 2.0) }' || fail "systemd exposure score ${score:-?} (want < 2.0)"
    echo "systemd unit: verify clean, exposure $score"
else
    echo "systemd-analyze not installed: unit not verified here"
fi

for s in "$SRC"/deploy/scripts/*.sh; do
    case "$(head -1 "$s")" in
    *bash*) bash -n "$s" || fail "syntax: $s" ;;
    *) sh -n "$s" || fail "syntax: $s" ;;
    esac
done
echo "ok: deploy/ manifests, haproxy.cfg, systemd unit, scripts"
