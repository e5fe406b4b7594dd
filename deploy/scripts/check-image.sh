#!/usr/bin/env bash
# check-image.sh — builds deploy/Dockerfile for real and runs the image's own
# programs against a test subject. A documented manual check (docs/DEPLOY.md
# "Checking the image"), not a CI test: it downloads a Debian base system and
# the build stage's packages and takes minutes.
#
#   sudo deploy/scripts/check-image.sh [--keep]      (from the repository root)
#
# Steps, each with a line on stdout:
#   1. podman, buildah and debootstrap from Debian's own packages (installed
#      with apt when missing and we are root);
#   2. a Debian 12 base image with no registry: `debootstrap --variant=minbase
#      bookworm`, then `podman import` (kept as localhost/blush-debian:12 and
#      reused on later runs; BLUSH_CHECK_REBASE=1 makes it again);
#   3. `podman build --isolation=chroot` of deploy/Dockerfile with that base
#      (--build-arg DEBIAN_IMAGE), the runtime stage, tagged
#      localhost/blush/blushd:check;
#   4. `podman image mount` of the result, copied to a scratch root (the
#      mount may be read-only), and inside it with chroot, as the image's
#      uid 10001: the image's `blush info` describes a test subject (the
#      repository's 40² tests/fuzz/corpus/fuzz_subject/valid_40.exr), the
#      image's entrypoint (blushd-run) starts its blushd on it, the image's
#      health check gets 200 from /healthz, and the image's `blush-client
#      watch` receives one hemoglobin frame (EXR), which the host checks is
#      an OpenEXR file. The image's `blush synth` must work too: it reads
#      the face mesh from the installed data folder (docs/FILES.md "Data
#      files"), which the image carries.
# Running a container (`podman run`) is avoided on purpose: it needs
# namespaces that sandboxed machines often refuse; chroot needs only root.
#
# Environment: BLUSH_CHECK_DIR (scratch, default a new temporary folder,
# removed unless --keep), BLUSH_DEBIAN_MIRROR (default
# http://deb.debian.org/debian), BLUSH_PODMAN_STORAGE (a storage driver,
# e.g. vfs where overlay mounts are refused; default: podman's own).
# Installing podman enables its systemd units (the package's doing); nothing
# here starts them.
# Exit 0 when every step passed, 1 at the first failure (named), 2 on bad usage.
set -euo pipefail

keep=0
for a in "$@"; do
    case "$a" in
    --keep) keep=1 ;;
    -h | --help) sed -n '2,37p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "check-image.sh: unknown argument \"$a\" (try --help)" >&2; exit 2 ;;
    esac
done

src=$(cd "$(dirname "$0")/../.." && pwd)
[ -f "$src/deploy/Dockerfile" ] || { echo "check-image.sh: no deploy/Dockerfile under $src" >&2; exit 2; }
mirror=${BLUSH_DEBIAN_MIRROR:-http://deb.debian.org/debian}
storage=${BLUSH_PODMAN_STORAGE:-}
base=localhost/blush-debian:12
image=localhost/blush/blushd:check
work=${BLUSH_CHECK_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/blush-image-XXXXXX")}
mkdir -p "$work"
t_start=$(date +%s)
pid=""
mounted=0
proc_mounted=0

step() { printf '[%4ds] %s\n' "$(($(date +%s) - t_start))" "$*"; }
fail() { echo "check-image.sh: FAILED: $*" >&2; exit 1; }
# The wrapper below is a shell function named podman, so from here on
# `command -v podman` finds the function, not the program: the tool check
# uses `type -P`, which looks at PATH only.
podman() { if [ -n "$storage" ]; then command podman --storage-driver "$storage" "$@"; else command podman "$@"; fi; }
cleanup() {
    [ -n "$pid" ] && kill "$pid" 2>/dev/null && wait "$pid" 2>/dev/null
    [ "$mounted" = 1 ] && podman image unmount "$image" >/dev/null 2>&1
    [ "$proc_mounted" = 1 ] && umount "$work/root/proc"
    # --one-file-system: never follow a mount that is still there.
    if [ "$keep" = 0 ]; then rm -rf --one-file-system "$work"; else echo "kept $work"; fi
}
trap cleanup EXIT

# ---- 1. tools
[ "$(id -u)" = 0 ] || fail "needs root (podman image mount and chroot)"
need=()
for t in podman buildah debootstrap; do type -P "$t" >/dev/null || need+=("$t"); done
if [ ${#need[@]} -gt 0 ]; then
    step "installing ${need[*]} (Debian packages)"
    DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=300 install -y -qq --no-install-recommends "${need[@]}" >"$work/apt.log" 2>&1 ||
        { tail -5 "$work/apt.log"; fail "apt-get install ${need[*]}"; }
fi
step "tools: $(command podman --version), $(buildah --version | cut -d' ' -f1-3), debootstrap $(dpkg-query -W -f='${Version}' debootstrap)"

# ---- 2. base image
if [ "${BLUSH_CHECK_REBASE:-0}" = 1 ] || ! podman image exists "$base"; then
    step "debootstrap --variant=minbase bookworm from $mirror"
    debootstrap --variant=minbase bookworm "$work/rootfs" "$mirror" >"$work/debootstrap.log" 2>&1 ||
        { tail -5 "$work/debootstrap.log"; fail "debootstrap"; }
    # The image's apt needs its sources (debootstrap writes only the mirror).
    printf 'deb %s bookworm main\ndeb %s bookworm-updates main\n' "$mirror" "$mirror" >"$work/rootfs/etc/apt/sources.list"
    rm -rf "$work/rootfs/var/cache/apt/archives"/*.deb "$work/rootfs/var/lib/apt/lists"/*
    step "podman import as $base"
    tar -C "$work/rootfs" -c . | podman import - "$base" >/dev/null || fail "podman import"
    rm -rf "$work/rootfs"
else
    step "base image $base exists (BLUSH_CHECK_REBASE=1 makes it again)"
fi

# ---- 3. the image
step "podman build --isolation=chroot -f deploy/Dockerfile (runtime stage)"
t_build=$(date +%s)
# --format docker: the OCI format drops the Dockerfile's HEALTHCHECK.
podman build --isolation=chroot --format docker --build-arg DEBIAN_IMAGE="$base" --target runtime \
    -f "$src/deploy/Dockerfile" --ignorefile "$src/deploy/Dockerfile.dockerignore" -t "$image" "$src" \
    >"$work/build.log" 2>&1 || { tail -20 "$work/build.log"; fail "podman build (log: $work/build.log)"; }
build_s=$(($(date +%s) - t_build))
size=$(podman image inspect --format '{{.Size}}' "$image")
health=$(podman image inspect --format '{{.Config.Healthcheck}}' "$image" 2>/dev/null || true)
step "built $image in ${build_s} s, $((size / 1048576)) MiB; health check ${health:-none}"

# ---- 4. the image's programs, inside its root
mnt=$(podman image mount "$image") || fail "podman image mount"
mounted=1
root=$work/root
mkdir -p "$root"
cp -a "$mnt/." "$root/"
podman image unmount "$image" >/dev/null && mounted=0
mkdir -p "$root/tmp/check" && chown 10001:10001 "$root/tmp/check"
# What a container runtime would provide: /proc (CPU count, /proc/self) and
# the two character devices programs expect. No bind of the host's /dev.
mount -t proc proc "$root/proc" && proc_mounted=1 || step "note: /proc not mounted in the root"
[ -e "$root/dev/null" ] || mknod -m 666 "$root/dev/null" c 1 3 || true
[ -e "$root/dev/urandom" ] || mknod -m 666 "$root/dev/urandom" c 1 9 || true
# The image's own user and programs; PATH as the image sets it.
inroot() { chroot --userspec=10001:10001 "$root" /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin HOME=/tmp/check "$@"; }

step "image's blush: $(inroot blush --version)"
inroot blush synth --out /tmp/check/s --size 64 --seed 1 >"$work/synth.log" 2>&1 ||
    { cat "$work/synth.log"; fail "blush synth in the image (its data folder)"; }
step "image's blush synth: works ($(inroot blush info /tmp/check/s/subject.exr | grep -c dbias) bases at 64x64)"
mkdir -p "$root/tmp/check/subjects"
cp "$src/tests/fuzz/corpus/fuzz_subject/valid_40.exr" "$root/tmp/check/subjects/t.exr"
chown -R 10001:10001 "$root/tmp/check"
info=$(inroot blush info /tmp/check/subjects/t.exr) || fail "blush info in the image"
grep -q 'neutral     40x40' <<<"$info" || fail "blush info: $info"
step "image's blush info: $(head -1 <<<"$info"), $(grep -c dbias <<<"$info") bases"

port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
mport=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
chroot --userspec=10001:10001 "$root" /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin \
    BLUSHD_SUBJECTS=/tmp/check/subjects BLUSHD_LISTEN=127.0.0.1:$port BLUSHD_METRICS=127.0.0.1:$mport \
    BLUSHD_NAME=check /usr/local/bin/blushd-run >"$work/blushd.log" 2>&1 &
pid=$!
for _ in $(seq 100); do grep -q "listening on port" "$work/blushd.log" && break; sleep 0.1; done
grep -q "listening on port" "$work/blushd.log" || { cat "$work/blushd.log"; fail "the image's blushd did not start"; }
ok=0
for _ in $(seq 50); do inroot blushd-healthcheck "127.0.0.1:$mport" && { ok=1; break; }; sleep 0.1; done
[ "$ok" = 1 ] || fail "/healthz did not answer 200"
step "the image's blushd-run started blushd; its blushd-healthcheck got 200 from /healthz"
inroot blush-client --connect "127.0.0.1:$port" watch t --content hemoglobin --encoding f32 --save exr --count 1 \
    --out /tmp/check/frames >"$work/watch.log" 2>&1 || { cat "$work/watch.log"; fail "blush-client watch in the image"; }
frame=$(find "$root/tmp/check/frames" -type f -name '*.exr' | head -1)
[ -n "$frame" ] || { cat "$work/watch.log"; fail "no frame saved"; }
[ "$(head -c 4 "$frame" | od -An -tx1 | tr -d ' \n')" = 762f3101 ] || fail "$frame is not an OpenEXR file"
step "a hemoglobin frame served: $(basename "$frame"), $(stat -c %s "$frame") bytes (OpenEXR)"
kill -TERM "$pid"
wait "$pid" && st=0 || st=$?
pid=""
[ "$st" = 0 ] || { cat "$work/blushd.log"; fail "blushd exited $st on SIGTERM"; }
grep -q "stopped" "$work/blushd.log" || fail "blushd did not log its clean stop"
step "PASS: image built and its blushd, blush, blush-client, entrypoint and health check work (total $(($(date +%s) - t_start)) s, build ${build_s} s)"
