#!/usr/bin/env bash
# The module rules of docs/ARCHITECTURE.md, checked on the sources: a folder
# includes another folder only through that folder's public header, and
# only the folders it may depend on. Prints the include graph of modules.
# $1 = build bin dir (unused), $2 = source root.
set -euo pipefail
SRC=$2
exec /usr/bin/python3 - "$SRC" <<'PY'
import os, re, sys
src = sys.argv[1]
# folder -> (its public headers, the folders it may include)
modules = {
    'arkit':    ({'arkit.h'}, set()),
    'take':     ({'take.h'}, {'arkit'}),
    'rig':      ({'rig.h'}, set()),
    'skin':     ({'skin.h'}, {'rig'}),
    'face':     ({'face.h'}, {'rig', 'arkit', 'take'}),
    'protocol': ({'wire.h', 'ws.h'}, {'arkit'}),
    'render':   ({'rnd.h'}, {'arkit', 'rig', 'skin', 'face'}),
    'client':   ({'blush_client.h'}, {'arkit', 'take', 'protocol', 'rig'}),
    'server':   (set(), {'arkit', 'rig', 'skin', 'face', 'protocol', 'render'}),
    'tools':    (set(), {'arkit', 'rig', 'skin', 'face', 'render'}),
}
# Every header of the tree, to know which folder a quoted include comes from.
owner = {}
for m in modules:
    for d, _, fs in os.walk(os.path.join(src, m)):
        for f in fs:
            if f.endswith('.h'):
                owner.setdefault(f, set()).add(m)
bad = []
edges = set()
for m, (public, allowed) in modules.items():
    for d, _, fs in os.walk(os.path.join(src, m)):
        if '/web' in d or 'node_modules' in d:
            continue
        for f in fs:
            if not f.endswith(('.c', '.h', '.cpp')):
                continue
            p = os.path.join(d, f)
            for inc in re.findall(r'^\s*#\s*include\s+"([^"]+)"', open(p, encoding='utf-8').read(), re.M):
                homes = owner.get(os.path.basename(inc), set())
                if not homes or m in homes:
                    continue
                home = sorted(homes)[0]
                edges.add((m, home))
                rel = os.path.relpath(p, src)
                if home not in allowed:
                    bad.append(f'{rel}: {m}/ may not include {home}/ ("{inc}")')
                elif os.path.basename(inc) not in modules[home][0]:
                    bad.append(f'{rel}: "{inc}" is internal to {home}/ (its public header: {", ".join(sorted(modules[home][0]))})')
print('module include graph:')
for a, b in sorted(edges):
    print(f'  {a} -> {b}')
# No cycle among modules.
graph = {}
for a, b in edges:
    graph.setdefault(a, set()).add(b)
def cyc(n, seen, path):
    for k in graph.get(n, ()):
        if k in path:
            return path[path.index(k):] + [k]
        if k not in seen:
            seen.add(k)
            c = cyc(k, seen, path + [k])
            if c:
                return c
    return None
for n in list(graph):
    c = cyc(n, {n}, [n])
    if c:
        bad.append('cycle: ' + ' -> '.join(c))
        break
for b in bad:
    print('FAIL: ' + b)
if bad:
    sys.exit(1)
print(f'ok: {len(edges)} module edges, every one through a public header, no cycle')
PY
