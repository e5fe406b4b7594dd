#!/bin/sh
# runtime-packages.sh BINARY... — prints the Debian packages that hold the
# shared libraries the given programs load, one a line, sorted. The image's
# build stage (deploy/Dockerfile) runs it on the programs it just built, so
# the final stage installs exactly the runtime libraries of this build --
# never a -dev package, a compiler or the build tools -- and the list cannot
# drift from what scripts/install-deps.sh put in the build stage.
#
# Libraries that are loaded with dlopen() do not show in ldd: when a program
# links libEGL, Mesa's EGL vendor library and DRI drivers (software
# rendering through llvmpipe) are added by name.
set -eu
[ $# -ge 1 ] || { echo "usage: runtime-packages.sh BINARY..." >&2; exit 2; }

owner() { # the package that owns a file; tries the merged-/usr twin too
    for f in "$1" "$(readlink -f "$1")"; do
        case "$f" in
        /usr/*) alt=${f#/usr} ;;
        *) alt=/usr$f ;;
        esac
        for p in "$f" "$alt"; do
            o=$(dpkg-query -S "$p" 2>/dev/null | head -1 | cut -d: -f1) || true
            if [ -n "$o" ]; then echo "$o"; return 0; fi
        done
    done
    echo "runtime-packages: no package owns $1" >&2
    return 1
}

tmp=$(mktemp)
trap 'rm -f "$tmp"' EXIT
for bin in "$@"; do
    [ -x "$bin" ] || { echo "runtime-packages: $bin is not a program" >&2; exit 1; }
    # "libfoo.so.1 => /path/libfoo.so.1 (0x...)"; a "not found" is fatal.
    if ldd "$bin" | grep -q 'not found'; then
        ldd "$bin" | grep 'not found' >&2
        exit 1
    fi
    for lib in $(ldd "$bin" | awk '$2 == "=>" && $3 ~ /^\// { print $3 }'); do
        owner "$lib" >>"$tmp"
    done
    if ldd "$bin" | grep -q 'libEGL\.so'; then
        printf '%s\n' libegl-mesa0 libgl1-mesa-dri >>"$tmp"
    fi
done
sort -u "$tmp"
