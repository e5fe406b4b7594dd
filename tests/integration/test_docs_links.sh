#!/usr/bin/env bash
# Every reference in docs/*.md, README.md, the programs' --help texts and
# the scripts' header comments (what a user reads) resolves inside this
# repository, and none talks to the project's writers instead of its readers:
#   - Markdown links and images with a relative target: the file exists;
#   - paths in the text that start with a top-level folder of the repository
#     (scripts/demo.sh, data/face/ATTRIBUTION.md, ...): they exist;
#   - the folders .gitignore names at the root (build/, build-*/, out/) are
#     made by a run, not shipped, so what exists there depends on what ran
#     before the test: a path under out/demo/ must be one the demo scripts
#     write ($OUT/REST in scripts/demo.sh or $out/REST in run-demo.sh, or
#     a file in a folder they name); any
#     other path under such a folder is a user's own output (an example
#     --out) and is not looked up; a Markdown link into one always fails
#     (it is dead in a fresh clone);
#   - no tracker references ("issue 16", "issue #3", "closing note") and no
#     notes folders (a path with a notes/ folder that is not in the
#     repository, or a workplace path such as /work/...): a reader can open
#     neither;
#   - a document named by file name (CLIENT.md, LAYOUT.md): such a file
#     exists next to the text, at the root, or somewhere in the repository;
#   - "MODEL.md section N": docs/MODEL.md has a heading "## N.";
#   - nothing points outside the repository (../shared/, a shared/ folder).
# Two paths are made by the user, not shipped, and are allowed by name:
# deploy/secrets (docker-compose.yml's header) and tests/web/node_modules
# (npm ci). A path written as name.[ch] resolves when name.c or name.h does.
# The help texts are those of blush, every blush command and benchmark,
# blushd, and blush-client and each of its commands.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-links-XXXXXX")
trap 'rm -rf "$T"' EXIT

# Help texts, one file each (commands are read from the top-level usage).
help() { "$@" --help >"$T/help_$(echo "$*" | sed 's|.*/||; s/ /_/g').txt" 2>&1 || true; }
# BLUSH_DOCS_HELP_DIR: a folder to keep the help texts in and take them
# from on the next run (test_docs_links_rules checks one build four times).
HELP_DIR=${BLUSH_DOCS_HELP_DIR:-}
if [ -n "$HELP_DIR" ] && ls "$HELP_DIR"/help_*.txt >/dev/null 2>&1; then
    cp "$HELP_DIR"/help_*.txt "$T/"
else
    help "$BIN/blush"
    for c in $("$BIN/blush" --help | awk '/^commands:/{on=1; next} on && NF {print $1}'); do help "$BIN/blush" "$c"; done
    for b in $("$BIN/blush" bench --help | awk '/^benchmarks:/{on=1; next} on && NF {print $1}'); do help "$BIN/blush" bench "$b"; done
    help "$BIN/blushd"
    help "$BIN/blush-client"
    for c in $("$BIN/blush-client" --help | awk '/^commands:/{on=1; next} on && NF {print $1}'); do help "$BIN/blush-client" "$c"; done
    [ -z "$HELP_DIR" ] || { mkdir -p "$HELP_DIR" && cp "$T"/help_*.txt "$HELP_DIR/"; }
fi
n=$(ls "$T" | wc -l)
[ "$n" -ge 15 ] || { echo "FAIL: only $n help texts collected"; ls "$T"; exit 1; }

# The scripts' header comments (their usage text), one file each.
for f in "$SRC"/scripts/*.sh "$SRC"/deploy/scripts/*.sh; do
    awk 'NR > 1 && !/^#/ {exit} NR > 1 {print}' "$f" >"$T/script_$(basename "$f").txt"
done

# The source folder this build was configured from (help texts print it).
BUILD_SRC=$(sed -n 's/^CMAKE_HOME_DIRECTORY:INTERNAL=//p' "$BIN/../CMakeCache.txt" 2>/dev/null || true)

python3 - "$SRC" "$T" "$BUILD_SRC" <<'EOF'
import os, re, sys, glob, fnmatch
src, helpdir = sys.argv[1], sys.argv[2]
# Root folders .gitignore names ("/out/", "/build-*/"): made by a run.
run_dirs = []
gi = os.path.join(src, '.gitignore')
if os.path.exists(gi):
    for l in open(gi, encoding='utf-8'):
        m = re.match(r'^/([\w.*-]+)/\s*$', l)
        if m:
            run_dirs.append(m.group(1))
def made_by_run(first):
    return any(fnmatch.fnmatchcase(first, g) for g in run_dirs)
top = {d for d in os.listdir(src) if os.path.isdir(os.path.join(src, d)) and not d.startswith('.')
       and not made_by_run(d)}
# What the demo writes under its folder (out/demo/): the paths the two demo
# scripts name under their output variable.
demo_writes = set()
for f, var in (('scripts/demo.sh', 'OUT'), ('scripts/run-demo.sh', 'out')):
    fp = os.path.join(src, f)
    if os.path.exists(fp):
        for m in re.finditer(r'\$\{?' + var + r'\}?/([\w.-]+(?:/[\w.-]+)*)', open(fp, encoding='utf-8').read()):
            demo_writes.add(m.group(1))
def demo_path_ok(rest):
    rest = rest.rstrip('/')
    # A path the scripts name, a folder above one, or a file inside a folder
    # they name (out/demo/frames/ is filled by blush-client watch).
    return rest == '' or any(w == rest or w.startswith(rest + '/') or rest.startswith(w + '/') for w in demo_writes)
names = {}
for root, dirs, files in os.walk(src):
    dirs[:] = [d for d in dirs if not d.startswith('.') and not (root == src and d.startswith('build'))]
    for f in files:
        names.setdefault(f, []).append(os.path.join(root, f))
model = open(os.path.join(src, 'docs/MODEL.md'), encoding='utf-8').read()
model_sections = set(re.findall(r'^## (\d+)\.', model, re.M))

made_by_user = ('deploy/secrets', 'tests/web/node_modules')
texts = [(p, os.path.dirname(p)) for p in sorted(glob.glob(os.path.join(src, 'docs/*.md')))]
# data/spectra/ is copied unchanged with its provenance (upstream paths,
# the workplace folder it came from): not checked.
texts += [(p, os.path.dirname(p)) for p in sorted(glob.glob(os.path.join(src, 'data/*/*.md')))
          if '/data/spectra/' not in p]
upstream = {'CREDITS.md'}  # ATTRIBUTION.md cites the upstream project's own file
texts.append((os.path.join(src, 'README.md'), src))
texts += [(p, src) for p in sorted(glob.glob(os.path.join(helpdir, 'help_*.txt')))]
texts += [(p, src) for p in sorted(glob.glob(os.path.join(helpdir, 'script_*.txt')))]

bad = []
def where(p):
    if p.startswith(src):
        return os.path.relpath(p, src)
    b = os.path.basename(p)
    if b.startswith('script_'):
        return 'header of ' + b[7:-4]
    return 'help: ' + b[5:-4].replace('_', ' ')
tracker = re.compile(r'(?i)\b(issues?\s*#?\d+|closing notes?|the tracker)\b')
notes = re.compile(r'(?<![\w.-])((?:/?[\w.-]+/)*notes/[\w./-]*)')
for path, base in texts:
    text = open(path, encoding='utf-8').read()
    # A help text may print this build's own source folder (a default path).
    for r in {x for x in (os.path.realpath(src), os.path.abspath(src), sys.argv[3]) if x}:
        text = text.replace(r, '<source>')
    # Fenced blocks hold commands with made-up file names: skip them for
    # file-name checks, but keep them for repository paths.
    prose = re.sub(r'```.*?```', '', text, flags=re.S)
    for line_no, line in enumerate(text.splitlines(), 1):
        loc = '%s:%d' % (where(path), line_no)
        for m in re.finditer(r'!?\[[^\]]*\]\(([^)\s]+)\)', line):
            t = m.group(1)
            if re.match(r'[a-z]+:', t) or t.startswith('#'):
                continue
            t = t.split('#')[0]
            if made_by_run(os.path.normpath(os.path.join(os.path.relpath(base, src), t)).split('/')[0]):
                bad.append('%s: link target %s is in a folder a run makes, not in the repository' % (loc, t))
                continue
            if not os.path.exists(os.path.normpath(os.path.join(base, t))):
                bad.append('%s: link target %s does not exist' % (loc, t))
        for m in re.finditer(r'(?<![\w./<-])((?:[\w.-]+/)+[\w-]+(?:\.[\w-]+)*)(\.\[[a-z]+\])?', line):
            p = m.group(1).rstrip('.')
            first = p.split('/')[0]
            if any(c in p for c in '<*') or p.startswith(made_by_user):
                continue
            if made_by_run(first):
                rest = p[len(first) + 1:]
                if first == 'out' and (rest == 'demo' or rest.startswith('demo/')):
                    if not demo_path_ok(rest[5:]):
                        bad.append('%s: path %s is not one the demo writes (scripts/demo.sh, scripts/run-demo.sh)'
                                   % (loc, p))
                continue
            if first not in top and not p.endswith('.md'):
                continue
            cands = [p] if not m.group(2) else [p + '.' + e for e in m.group(2)[1:-1]]
            if not any(os.path.exists(os.path.join(r, c)) for r in (src, base) for c in cands):
                bad.append('%s: path %s does not exist' % (loc, p + (m.group(2) or '')))
        for m in tracker.finditer(line):
            bad.append('%s: a tracker reference ("%s") a reader cannot follow' % (loc, m.group(1)))
        if re.search(r'(?<![\w.-])/work/', line):
            bad.append('%s: a workplace path outside the repository: %s' % (loc, line.strip()[:100]))
        for m in notes.finditer(line):
            n = m.group(1)
            if n.startswith('/') or not any(os.path.exists(os.path.join(r, n)) for r in (src, base)):
                bad.append('%s: cites a notes folder that is not in the repository: %s' % (loc, n))
        if '../shared' in line or re.search(r'(?<![\w.-])shared/(docs|data|assets)', line):
            bad.append('%s: points outside the repository: %s' % (loc, line.strip()[:100]))
        for m in re.finditer(r'MODEL\.md(?:\'s)? sections? (\d+)', line):
            if m.group(1) not in model_sections:
                bad.append('%s: docs/MODEL.md has no section %s' % (loc, m.group(1)))
    for m in re.finditer(r'(?<![\w/.-])([A-Za-z][\w-]*\.md)\b', prose):
        f = m.group(1)
        if os.path.exists(os.path.join(base, f)) or f in names or f in upstream:
            continue
        line_no = prose[:m.start()].count('\n') + 1
        bad.append('%s: %s is not a file of this repository' % (where(path), f))
for b in sorted(set(bad)):
    print('FAIL:', b)
if bad:
    sys.exit(1)
print('ok: %d texts, every reference resolves' % len(texts))
EOF
