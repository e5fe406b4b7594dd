# Sourced by the browser tests (tests/integration/test_web_*.sh) after they
# define SRC and fail: finds Chromium (CHROMIUM, else the one on PATH) and
# node, and installs playwright-core from tests/web's lock file once; a lock
# keeps two runs from installing at the same time.
CHROMIUM=${CHROMIUM:-$(command -v chromium || true)}
[ -n "$CHROMIUM" ] || fail "chromium not found (scripts/install-deps.sh installs it)"
command -v node >/dev/null || fail "node not found (scripts/install-deps.sh installs nodejs)"
if [ ! -f "$SRC/tests/web/node_modules/playwright-core/package.json" ]; then
    command -v npm >/dev/null || fail "npm not found"
    (
        flock 9
        [ -f "$SRC/tests/web/node_modules/playwright-core/package.json" ] ||
            npm ci --prefix "$SRC/tests/web" --no-audit --no-fund --loglevel=error
    ) 9>"$SRC/tests/web/.install.lock" || fail "npm ci in tests/web"
fi
