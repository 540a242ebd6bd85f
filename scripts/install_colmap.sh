#!/usr/bin/env bash
# A newer COLMAP beside Debian 12's 3.8, for benchmarks and the tests that
# compare versions: Debian's own package of that version in a minimal tree of
# its own (debootstrap, then apt inside it), run with that tree's loader and
# libraries through a wrapper on PATH. Nothing of the host changes but the
# wrapper; no mounts are left behind, and running it needs no chroot.
#
#   scripts/install_colmap.sh 4.2    # Debian unstable's COLMAP 4.2 -> colmap-4.2
#   scripts/install_colmap.sh 3.10   # Debian 13's COLMAP 3.10      -> colmap-3.10
#
# Idempotent: a tree that already runs is kept. The tree goes to
# $RGM_COLMAP_TREES/<suite> (default /srv/rgm-colmap), the wrapper to
# $RGM_COLMAP_BIN (default /usr/local/bin). About 1-5 minutes and 1.3 GB.
# Prints the wrapper's path on its last line.
set -euo pipefail
VERSION="${1:?usage: scripts/install_colmap.sh 4.2|3.10}"
case "$VERSION" in
  4.2) SUITE=sid ;;
  3.10) SUITE=trixie ;;
  *) echo "install_colmap: unknown version '$VERSION' (4.2 or 3.10)" >&2; exit 2 ;;
esac
TREES="${RGM_COLMAP_TREES:-/srv/rgm-colmap}"
BIN="${RGM_COLMAP_BIN:-/usr/local/bin}"
R="$TREES/$SUITE"
WRAPPER="$BIN/colmap-$VERSION"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

mirror=$(grep -h -m1 -E '^URIs:' /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '{print $2}' || true)
[ -n "$mirror" ] || mirror=$(grep -h -m1 -E '^deb ' /etc/apt/sources.list 2>/dev/null | awk '{print $2}' || true)
[ -n "$mirror" ] || mirror=http://deb.debian.org/debian

write_wrapper() {
  $SUDO mkdir -p "$BIN"
  $SUDO tee "$WRAPPER" >/dev/null <<EOW
#!/bin/bash
# COLMAP $VERSION from $R (scripts/install_colmap.sh), headless.
L=$R/usr/lib/x86_64-linux-gnu
export QT_QPA_PLATFORM=offscreen
exec $R/lib64/ld-linux-x86-64.so.2 --library-path \$L:$R/lib/x86_64-linux-gnu:\$L/blas:\$L/lapack $R/usr/bin/colmap "\$@"
EOW
  $SUDO chmod +x "$WRAPPER"
}

# grep reads all of the output (grep -q would stop at the match, and colmap's
# SIGPIPE would fail the pipeline under pipefail).
works() { [ -x "$R/usr/bin/colmap" ] && "$WRAPPER" help 2>&1 | grep "COLMAP $VERSION" > /dev/null; }

if [ -x "$WRAPPER" ] && works; then
  echo "install_colmap: COLMAP $VERSION already in $R" >&2
  echo "$WRAPPER"
  exit 0
fi
command -v debootstrap >/dev/null || {
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends debootstrap >/dev/null
}
$SUDO mkdir -p "$TREES"
# Each download step is tried twice (a mirror's hiccup should not fail a test run).
bootstrap() {
  $SUDO rm -rf "$R"
  $SUDO debootstrap --variant=minbase "$SUITE" "$R" "$mirror" > "$R.debootstrap.log" 2>&1
}
install_colmap() {
  $SUDO cp /etc/resolv.conf "$R/etc/resolv.conf" 2>/dev/null || true
  $SUDO chroot "$R" bash -c 'apt-get -o Acquire::Check-Valid-Until=false update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends colmap' \
    > "$R.install.log" 2>&1
}
if [ ! -x "$R/usr/bin/apt-get" ]; then
  echo "install_colmap: debootstrap $SUITE into $R (log $R.debootstrap.log)" >&2
  bootstrap || { echo "install_colmap: debootstrap failed, trying again" >&2; sleep 10; bootstrap; } || {
    echo "install_colmap: debootstrap failed, see $R.debootstrap.log" >&2; tail -5 "$R.debootstrap.log" >&2; exit 1; }
fi
if [ ! -x "$R/usr/bin/colmap" ]; then
  echo "install_colmap: apt-get install colmap in $R (log $R.install.log)" >&2
  install_colmap || { echo "install_colmap: apt-get failed, trying again" >&2; sleep 10; install_colmap; } || {
    echo "install_colmap: apt-get failed, see $R.install.log" >&2; tail -5 "$R.install.log" >&2; exit 1; }
fi
write_wrapper
works || { echo "install_colmap: $WRAPPER does not run COLMAP $VERSION:" >&2; "$WRAPPER" help 2>&1 | head -3 >&2; exit 1; }
echo "install_colmap: COLMAP $VERSION ready: $WRAPPER" >&2
echo "$WRAPPER"
