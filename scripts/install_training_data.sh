#!/usr/bin/env bash
# Installs the photographs used as textures for synthetic training pairs:
# Debian's wallpaper packages (about 80 distinct photos and artworks).
set -euo pipefail
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
  plasma-workspace-wallpapers mate-backgrounds lomiri-wallpapers >/dev/null
echo "training photos: $(find /usr/share/backgrounds /usr/share/wallpapers -type f \( -name '*.jpg' -o -name '*.png' \) | wc -l) files"
