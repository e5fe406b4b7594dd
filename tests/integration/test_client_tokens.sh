#!/usr/bin/env bash
# blush-client's token and address messages: a token from BLUSH_TOKEN or
# --token-file (a token on the command line shows in ps); a server with a
# tokens file that gets no token says it needs one (not "unknown token");
# a viewer's set prints the FORBIDDEN error alone; the client pointed at
# blushd's web port names the protocol port at once instead of waiting
# for a WELCOME. $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-tokens-XXXXXX")
SERVER=
cleanup() {
    if [ -n "$SERVER" ]; then kill -TERM "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true; fi
    rm -rf "$T"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; [ -f "$T/blushd.log" ] && tail -n 8 "$T/blushd.log"; exit 1; }

"$BIN/blush" synth --out "$T/synth" --size 32 --seed 2 >"$T/synth.log" 2>&1 || fail "synth"
mkdir -p "$T/subjects"
cp "$T/synth/subject.exr" "$T/subjects/face.exr"
OP=op-$RANDOM$RANDOM$RANDOM
VIEW=view-$RANDOM$RANDOM$RANDOM
printf 'operator %s stage\nviewer %s audience\n' "$OP" "$VIEW" >"$T/tokens"
"$BIN/blushd" --subjects "$T/subjects" --listen 127.0.0.1:0 --port-file "$T/port" --http 127.0.0.1:0 \
    --http-port-file "$T/http-port" --tokens "$T/tokens" --threads 1 2>"$T/blushd.log" &
SERVER=$!
for _ in $(seq 1 200); do [ -s "$T/port" ] && [ -s "$T/http-port" ] && break; sleep 0.05; done
[ -s "$T/http-port" ] || fail "blushd did not start"
PORT=$(cat "$T/port")
C=(--connect "127.0.0.1:$PORT")

# No token at all: the server needs one, and says how to give it.
unset BLUSH_TOKEN
rc=0; out=$("$BIN/blush-client" "${C[@]}" subjects --timeout 5 2>&1) || rc=$?
[ "$rc" = 1 ] || fail "no token: exit $rc: $out"
grep -qF "this server needs a token (--token, BLUSH_TOKEN" <<<"$out" || fail "no token: $out"
if grep -q "unknown token" <<<"$out"; then fail "no token reads as an unknown one: $out"; fi
# A wrong token is still an unknown token.
rc=0; out=$("$BIN/blush-client" "${C[@]}" --token nope-nope-nope subjects --timeout 5 2>&1) || rc=$?
[ "$rc" = 1 ] && grep -q "unknown token" <<<"$out" || fail "wrong token: exit $rc: $out"

# BLUSH_TOKEN and --token-file (first line, line end dropped).
out=$(BLUSH_TOKEN=$OP "$BIN/blush-client" "${C[@]}" subjects --timeout 5 2>&1) || fail "BLUSH_TOKEN: $out"
grep -q "^face " <<<"$out" || fail "BLUSH_TOKEN: no subject listed: $out"
printf '%s\r\n# not read\n' "$OP" >"$T/op.token"
out=$("$BIN/blush-client" "${C[@]}" --token-file "$T/op.token" subjects --timeout 5 2>&1) || fail "--token-file: $out"
grep -q "^face " <<<"$out" || fail "--token-file: no subject listed: $out"
# --token-file wins over BLUSH_TOKEN; --token with --token-file is refused.
out=$(BLUSH_TOKEN=nope-nope-nope "$BIN/blush-client" "${C[@]}" --token-file "$T/op.token" subjects --timeout 5 2>&1) ||
    fail "--token-file over BLUSH_TOKEN: $out"
rc=0; out=$("$BIN/blush-client" --token x --token-file "$T/op.token" subjects 2>&1) || rc=$?
[ "$rc" = 2 ] && grep -q "choose one" <<<"$out" || fail "--token and --token-file: exit $rc: $out"
: >"$T/empty.token"
rc=0; out=$("$BIN/blush-client" "${C[@]}" --token-file "$T/empty.token" subjects 2>&1) || rc=$?
[ "$rc" = 2 ] && grep -qF -- "--token-file $T/empty.token: the first line is empty" <<<"$out" ||
    fail "empty token file: exit $rc: $out"
rc=0; out=$("$BIN/blush-client" "${C[@]}" --token-file "$T/missing.token" subjects 2>&1) || rc=$?
[ "$rc" = 2 ] && grep -q "missing.token: No such file" <<<"$out" || fail "missing token file: exit $rc: $out"

# A viewer's set: the FORBIDDEN error, and no warning about holders first.
rc=0; out=$(BLUSH_TOKEN=$VIEW "$BIN/blush-client" "${C[@]}" set face/v anger=0.5 --timeout 5 2>&1) || rc=$?
[ "$rc" = 1 ] || fail "viewer set: exit $rc: $out"
grep -q "FORBIDDEN" <<<"$out" || fail "viewer set: no FORBIDDEN: $out"
if grep -q "nobody else holds" <<<"$out"; then fail "viewer set warned about holders: $out"; fi
[ "$(wc -l <<<"$out")" = 1 ] || fail "viewer set printed more than the error: $out"

# The web port: named as such, with the protocol port, well before the
# 5 s handshake timeout.
t0=$(date +%s%N)
rc=0; out=$(BLUSH_TOKEN=$OP timeout 20 "$BIN/blush-client" --connect "127.0.0.1:$(cat "$T/http-port")" subjects 2>&1) ||
    rc=$?
ms=$((($(date +%s%N) - t0) / 1000000))
[ "$rc" = 1 ] || fail "web port: exit $rc: $out"
grep -qF "this is blushd's web port; the protocol port is $PORT (--connect 127.0.0.1:$PORT)" <<<"$out" ||
    fail "web port: $out"
[ "$ms" -lt 4000 ] || fail "web port: the answer took $ms ms (a handshake timeout?)"
# A watch (which reconnects) stops too: the same port would answer the same.
rc=0; out=$(BLUSH_TOKEN=$OP timeout 20 "$BIN/blush-client" --connect "127.0.0.1:$(cat "$T/http-port")" \
    watch face/w --content hemoglobin --duration 10 2>&1) || rc=$?
[ "$rc" = 1 ] && grep -qF "the protocol port is $PORT" <<<"$out" || fail "watch on the web port: exit $rc: $out"
# The viewer's own requests on that port still work.
exec 3<>"/dev/tcp/127.0.0.1/$(cat "$T/http-port")"
printf 'GET / HTTP/1.1\r\nHost: x\r\n\r\n' >&3
head -n 1 <&3 | grep -q "^HTTP/1.1 200" || fail "the web port no longer serves the viewer"
exec 3<&-
kill -TERM "$SERVER"
wait "$SERVER" || fail "blushd did not stop cleanly"
SERVER=
echo "ok: BLUSH_TOKEN, --token-file, 'needs a token', a viewer's set, the web port named (${ms} ms)"
