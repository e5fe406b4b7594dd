#!/usr/bin/env bash
# Installs the Debian 12 packages Blush builds and tests against.
# Idempotent: packages already present are skipped by apt.
set -euo pipefail
pkgs=(
  build-essential cmake pkg-config git
  libuv1-dev libopenexr-dev openexr
  libopencv-core-dev libopencv-imgproc-dev
  libopencv-contrib-dev  # mcc: `blush unmix --chart` (ColorChecker detection)
  libopencv-calib3d-dev libopencv-videoio-dev libopencv-imgcodecs-dev  # `blush capture`/`infer`: solvePnP, video
  libdlib-dev libdlib-data  # `blush capture`: face detector, 68-landmark model (non-commercial terms)
  libegl-dev libgles-dev libopengl-dev libgl-dev libegl-mesa0 libgl1-mesa-dri
  libpng-dev libturbojpeg0-dev libjson-c-dev libassimp-dev libfftw3-dev zlib1g-dev
  clang libclang-rt-14-dev
  haproxy openssl python3-yaml
  libnats-dev nats-server  # blushd --bus: the NATS C client; the tests start a real nats-server
  chromium
)
# The browser test's Node.js: Debian's only where none is there (the image's own nodejs includes npm and conflicts with Debian's npm).
command -v node >/dev/null || pkgs+=(nodejs npm)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO=sudo
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
