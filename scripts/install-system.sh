#!/usr/bin/env bash
# System packages for the GPU tests on CPU: Mesa's lavapipe Vulkan driver and
# the Vulkan loader. Prefers Mesa 25 from Debian bookworm-backports (faster
# kernels, more storage buffers per stage) and falls back to the release's
# Mesa when backports cannot be reached. Needs root (or sudo).
set -euo pipefail
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive

if [ -r /etc/os-release ] && grep -q 'VERSION_CODENAME=bookworm' /etc/os-release \
   && [ ! -e /etc/apt/sources.list.d/backports.sources ]; then
    $SUDO tee /etc/apt/sources.list.d/backports.sources >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi
$SUDO apt-get update -qq
if ! $SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 vulkan-tools python3-venv >/dev/null 2>&1; then
    echo "bookworm-backports unavailable; installing the release's Mesa" >&2
    $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 vulkan-tools python3-venv >/dev/null
fi
dpkg-query -W -f='${Package} ${Version}\n' mesa-vulkan-drivers libvulkan1
