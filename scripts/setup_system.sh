#!/usr/bin/env bash
# System packages hinflow needs on Debian 12 (bookworm); idempotent and quick when already done.
# Why backports: Debian 12's Mesa 22.3 lavapipe lacks `descriptorBindingPartiallyBound`, so SAPIEN fails with
# 'Failed to find a supported physical device "cpu"'. Mesa 25 from bookworm-backports renders on the CPU.
set -euo pipefail
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
mesa=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
if [[ "$mesa" == 25.* ]] && dpkg-query -W libegl1 >/dev/null 2>&1; then
  exit 0
fi
src=/etc/apt/sources.list.d/bookworm-backports.sources
if [ ! -f "$src" ]; then
  $SUDO tee "$src" >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
$SUDO apt-get install -y -qq libegl1 libgl1 >/dev/null  # EGL/GL for MuJoCo (optional LIBERO backend)
echo "system packages ready: mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)"
