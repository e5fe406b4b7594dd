#!/usr/bin/env bash
# Every reference in docs/*.md, README.md and the programs' --help texts
# resolves inside this repository (issue 14, item 16):
#   - Markdown links and images with a relative target: the file exists;
#   - paths in the text that start with a top-level folder of the repository
#     (scripts/demo.sh, data/face/ATTRIBUTION.md, ...): they exist;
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
help "$BIN/blush"
for c in $("$BIN/blush" --help | awk '/^commands:/{on=1; next} on && NF {print $1}'); do help "$BIN/blush" "$c"; done
for b in $("$BIN/blush" bench --help | awk '/^benchmarks:/{on=1; next} on && NF {print $1}'); do help "$BIN/blush" bench "$b"; done
help "$BIN/blushd"
help "$BIN/blush-client"
for c in $("$BIN/blush-client" --help | awk '/^commands:/{on=1; next} on && NF {print $1}'); do help "$BIN/blush-client" "$c"; done
n=$(ls "$T" | wc -l)
[ "$n" -ge 15 ] || { echo "FAIL: only $n help texts collected"; ls "$T"; exit 1; }

python3 - "$SRC" "$T" <<'EOF'
import os, re, sys, glob
src, helpdir = sys.argv[1], sys.argv[2]
top = {d for d in os.listdir(src) if os.path.isdir(os.path.join(src, d)) and not d.startswith('.') and d != 'build'}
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
texts += [(p, src) for p in sorted(glob.glob(os.path.join(helpdir, '*.txt')))]

bad = []
def where(p):
    return os.path.relpath(p, src) if p.startswith(src) else 'help: ' + os.path.basename(p)[5:-4].replace('_', ' ')
for path, base in texts:
    text = open(path, encoding='utf-8').read()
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
            if not os.path.exists(os.path.normpath(os.path.join(base, t))):
                bad.append('%s: link target %s does not exist' % (loc, t))
        for m in re.finditer(r'(?<![\w./<-])((?:[\w.-]+/)+[\w-]+(?:\.[\w-]+)*)(\.\[[a-z]+\])?', line):
            p = m.group(1).rstrip('.')
            first = p.split('/')[0]
            if any(c in p for c in '<*') or p.startswith(made_by_user):
                continue
            if first not in top and not p.endswith('.md'):
                continue
            cands = [p] if not m.group(2) else [p + '.' + e for e in m.group(2)[1:-1]]
            if not any(os.path.exists(os.path.join(r, c)) for r in (src, base) for c in cands):
                bad.append('%s: path %s does not exist' % (loc, p + (m.group(2) or '')))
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
