#!/usr/bin/env bash
# client/web/wire.js follows the C codec's one table of messages: the
# table as JSON (tests/web/wire_layout_json.c) against wire.js's LAYOUT, then
# wire.js's own vectors (tests/web/wire.test.mjs), in node without a
# browser. $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
command -v node >/dev/null || { echo "FAIL: node is not installed (scripts/install-deps.sh installs it)"; exit 1; }
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-wirejs-XXXXXX")
trap 'rm -rf "$T"' EXIT
"$BIN/../tests/wire_layout_json" >"$T/layout.json"
BLUSH_WIRE_LAYOUT="$T/layout.json" node --test "$SRC/tests/web/wire_layout.test.mjs" "$SRC/tests/web/wire.test.mjs"
