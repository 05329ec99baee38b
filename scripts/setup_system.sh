#!/usr/bin/env bash
# Install what s2r needs from the system when it is missing: a Vulkan driver SAPIEN can render with on the CPU
# (Mesa lavapipe >= 24.3; Debian 12 ships 22.3, so it comes from bookworm-backports) and the libraries cv2 needs.
# Idempotent: does nothing when rendering and cv2 already work. Usage: scripts/setup_system.sh PYTHON
set -euo pipefail
PY=${1:-.venv/bin/python}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR"

render_ok() { "$PY" -c "import sapien, sys; sapien.render.RenderSystem(); sys.exit(0)" >/dev/null 2>&1; }
cv2_ok() { "$PY" -c "import cv2" >/dev/null 2>&1; }

if render_ok && cv2_ok; then
  echo "setup: SAPIEN renders ($("$PY" -c 'import sapien; print(sapien.render.get_device_summary().splitlines()[0])' 2>/dev/null)) and cv2 imports: no system change needed"
  exit 0
fi
. /etc/os-release 2>/dev/null || true
if [ "$(id -u)" != 0 ] || [ "${ID:-}" != debian ]; then
  echo "setup: SAPIEN found no rendering device or cv2 failed to import, and this is not root on Debian, so nothing was installed." >&2
  echo "setup: install a Vulkan driver by hand: Mesa >= 24.3 lavapipe (Debian 12: 'apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1';" >&2
  echo "setup: Ubuntu 24.04+: 'apt-get install mesa-vulkan-drivers libvulkan1'), or your GPU's Vulkan driver; and libgl1 libglib2.0-0 for cv2." >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
if ! render_ok; then
  if [ "${VERSION_CODENAME:-}" = bookworm ] && ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    # the same mirror as the configured bookworm suite
    mirror=$(grep -rhs "^URIs:" /etc/apt/sources.list.d/debian.sources | head -1 | awk '{print $2}')
    mirror=${mirror:-http://deb.debian.org/debian}
    printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
      "$mirror" > /etc/apt/sources.list.d/s2r-backports.sources
    echo "setup: added bookworm-backports ($mirror) for Mesa >= 24.3"
  fi
  apt-get update -q
  if [ "${VERSION_CODENAME:-}" = bookworm ]; then
    apt-get install -y -q -t bookworm-backports mesa-vulkan-drivers libvulkan1
  else
    apt-get install -y -q mesa-vulkan-drivers libvulkan1
  fi
fi
cv2_ok || { apt-get update -q; apt-get install -y -q libgl1 libglib2.0-0; }
render_ok || { echo "setup: SAPIEN still finds no rendering device after installing Mesa; see README, 'What make setup installs'" >&2; exit 1; }
cv2_ok || { echo "setup: cv2 still fails to import" >&2; exit 1; }
echo "setup: system ready: $("$PY" -c 'import sapien; print(sapien.render.get_device_summary().splitlines()[0])')"
