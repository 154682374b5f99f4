#!/usr/bin/env bash
# The real-window GUI tier: Blender 4.3.2 from Debian trixie in a chroot, on Xvfb,
# driven by real X input events (xdotool). See tests/gui/README.md.
#
#   tests/gui/harness.sh root        only make (or reuse) the cached trixie root
#   tests/gui/harness.sh run [ZIP]   build the extension zip (unless given), then run the
#                                    scenario (tests/gui/driver.py) inside the root
#
# Environment:
#   ROPEMOCAP_GUI_ROOT   where the root lives (default ~/.cache/ropemocap/trixie-root)
#   ROPEMOCAP_GUI_OUT    artifacts folder (default tests/gui/out; must be inside the repo)
#   ROPEMOCAP_MIRROR     Debian mirror (default http://deb.debian.org/debian)
#   ROPEMOCAP_GUI_SCENARIO  addon (default: the animator's path), empties (the harness alone) or
#                           binary-build (tools/blender_build.py run by this Blender binary, no window)
#   ROPEMOCAP_GUI_DOCS=1    after a passing add-on run, copy its best screenshots to docs/gui_*.png
#   ROPEMOCAP_GUI_SESSION   capture file inside the repo to import, with its .truth.npz/.truth.json
#                           (default: sample_sessions/jump_rope.csv, else one made by make_session.py)
#
# Exit codes: 0 scenario passed, 1 scenario failed, 77 skipped (the reason is on
# stderr and in $OUT/skip_reason.txt), 2 usage. Mounts made here are ALWAYS
# undone on exit (trap), also on failure or Ctrl-C; stale mounts left by a killed
# run are undone at the start of the next one.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
ROOT=${ROPEMOCAP_GUI_ROOT:-$HOME/.cache/ropemocap/trixie-root}
ROOT=${ROOT%/}
case "$ROOT" in
  /*/*/*) ;;  # at least three levels deep: the root is deleted and re-made when half-made
  *) echo "gui-harness: ROPEMOCAP_GUI_ROOT must be an absolute path at least 3 levels deep (got '$ROOT')" >&2; exit 2 ;;
esac
OUT=${ROPEMOCAP_GUI_OUT:-$REPO/tests/gui/out}
MIRROR=${ROPEMOCAP_MIRROR:-http://deb.debian.org/debian}
# python3-numpy: Debian's blender runs on the system Python 3.13 and, unlike blender.org's
# builds, does not bring numpy (only recommends it), which the add-on's core needs.
PACKAGES="blender xvfb xdotool x11-utils imagemagick python3-numpy"
READY="$ROOT/.ropemocap-ready"       # written last: a half-made root is never reused
LOCK="$ROOT.lock"
INNER_REPO=/repo                      # where the repo is bind-mounted inside the root
SKIP=77

log() { echo "gui-harness: $*" >&2; }

skip() {
  mkdir -p "$OUT"
  echo "$*" > "$OUT/skip_reason.txt"
  log "SKIPPED: $*"
  exit $SKIP
}

# --- mounts -----------------------------------------------------------------
MOUNTED=()

mount_into_root() {  # mount_into_root ARGS... TARGET (TARGET is the last argument)
  local target=${!#}
  mkdir -p "$target"
  mount "$@"
  MOUNTED+=("$target")
}

unmount_all() {
  local i
  for ((i=${#MOUNTED[@]}-1; i>=0; i--)); do
    umount "${MOUNTED[$i]}" 2>/dev/null || umount -l "${MOUNTED[$i]}" 2>/dev/null || log "could not unmount ${MOUNTED[$i]}"
  done
  MOUNTED=()
  unmount_stale
}

unmount_stale() {  # anything still mounted below the root (a run killed with SIGKILL leaves these)
  local m
  [ -d "$ROOT" ] || return 0
  findmnt -rn -o TARGET | awk -v r="$ROOT/" 'index($0, r) == 1' | sort -r | while read -r m; do
    umount "$m" 2>/dev/null || umount -l "$m" 2>/dev/null || log "could not unmount stale $m"
  done
}

root_pids() {  # processes whose root directory is the trixie root (the driver, Xvfb, Blender)
  local link
  for link in /proc/[0-9]*/root; do
    if [ "$(readlink "$link" 2>/dev/null)" = "$ROOT" ]; then link=${link#/proc/}; echo "${link%/root}"; fi
  done
}

kill_root_processes() {  # they must not outlive the run: TERM, up to 5 s, then KILL
  local pids i
  pids=$(root_pids)
  [ -n "$pids" ] || return 0
  kill -TERM $pids 2>/dev/null || true
  for i in $(seq 50); do
    pids=$(root_pids); [ -n "$pids" ] || return 0
    sleep 0.1
  done
  kill -KILL $pids 2>/dev/null || true
  sleep 0.2
}

cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  kill_root_processes
  unmount_all
  exit $rc
}

# --- the root -----------------------------------------------------------------
need_root_user() {
  [ "$(id -u)" = 0 ] || skip "the GUI tier needs root (debootstrap, chroot and mount); run it as root or in a container"
}

ensure_debootstrap() {
  command -v debootstrap >/dev/null 2>&1 && return 0
  command -v apt-get >/dev/null 2>&1 || skip "debootstrap is not installed and there is no apt-get to install it"
  log "installing debootstrap with apt-get"
  if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap; } >&2; then
    skip "could not install debootstrap with apt-get (no network to the package mirror?)"
  fi
}

apt_install_in_root() {  # apt_install_in_root LOG: install $PACKAGES inside the root (proc and dev mounted)
  mount_into_root -t proc proc "$ROOT/proc"
  mount_into_root --bind /dev "$ROOT/dev"
  cp -L /etc/resolv.conf "$ROOT/etc/resolv.conf" 2>/dev/null || true
  if ! chroot "$ROOT" /usr/bin/env DEBIAN_FRONTEND=noninteractive LC_ALL=C.UTF-8 sh -c \
      "apt-get update -qq && apt-get install -y -qq --no-install-recommends $PACKAGES" > "$1" 2>&1 9>&-; then
    tail -5 "$1" >&2
    unmount_all
    skip "apt-get install $PACKAGES inside the trixie root failed (log: $1)"
  fi
  chroot "$ROOT" apt-get clean >/dev/null 2>&1 || true
}

ensure_root() {
  if [ -f "$READY" ] && [ "$(sed -n 2p "$READY")" = "$PACKAGES" ]; then
    log "reusing the cached root $ROOT ($(head -1 "$READY"))"
    return 0
  fi
  if [ -f "$READY" ]; then  # the package list grew: add to the cached root, no new debootstrap
    log "adding packages to the cached root: $PACKAGES"
    apt_install_in_root "$ROOT.apt.log"
    unmount_all
    { head -1 "$READY"; echo "$PACKAGES"; } > "$READY.new" && mv "$READY.new" "$READY"
    return 0
  fi
  ensure_debootstrap
  local release="$MIRROR/dists/trixie/Release" reachable=unknown
  if command -v curl >/dev/null 2>&1; then
    curl -fsS -m 20 -o /dev/null "$release" 2>/dev/null && reachable=yes || reachable=no
  elif command -v wget >/dev/null 2>&1; then
    wget -q -T 20 -O /dev/null "$release" 2>/dev/null && reachable=yes || reachable=no
  fi  # neither tool: let debootstrap find out
  [ "$reachable" != no ] || skip "cannot reach the Debian mirror $MIRROR (no network?), so the trixie root cannot be made"
  local t0=$SECONDS
  unmount_stale
  if findmnt -rn -o TARGET | awk -v r="$ROOT/" 'index($0, r) == 1' | grep -q .; then
    # never rm -rf through a bind mount of /dev or of the repo
    echo "gui-harness: something is still mounted below $ROOT; unmount it by hand" >&2; exit 1
  fi
  if [ -d "$ROOT" ] && [ -n "$(ls -A "$ROOT")" ] && [ ! -e "$ROOT/etc/debian_version" ] && [ ! -d "$ROOT/debootstrap" ]; then
    # a half-made root of ours has one of those; anything else is not ours to delete
    echo "gui-harness: $ROOT exists and is not a Debian root made here; remove it or set ROPEMOCAP_GUI_ROOT" >&2; exit 1
  fi
  rm -rf "$ROOT"
  mkdir -p "$ROOT"
  log "debootstrap --variant=minbase trixie $ROOT (first run only)"
  if ! debootstrap --variant=minbase trixie "$ROOT" "$MIRROR" > "$ROOT.debootstrap.log" 2>&1; then
    tail -5 "$ROOT.debootstrap.log" >&2
    skip "debootstrap of Debian trixie failed (log: $ROOT.debootstrap.log)"
  fi
  log "debootstrap took $((SECONDS - t0)) s; installing $PACKAGES"
  apt_install_in_root "$ROOT.apt.log"
  local version
  version=$(chroot "$ROOT" blender --version 2>/dev/null | head -1 || true)
  unmount_all
  case "$version" in
    Blender*) printf '%s\n%s\n' "$version" "$PACKAGES" > "$READY" ;;
    *) skip "blender was installed in the trixie root but 'blender --version' does not run there" ;;
  esac
  log "root ready in $((SECONDS - t0)) s: $(cat "$READY")"
}

# --- main -----------------------------------------------------------------------
cmd=${1:-run}; shift || true
case "$cmd" in
  root|run) ;;
  *) echo "usage: tests/gui/harness.sh root|run [ZIP]" >&2; exit 2 ;;
esac
case "$OUT" in
  "$REPO"/*) ;;
  *) echo "gui-harness: ROPEMOCAP_GUI_OUT must be inside the repo ($REPO), it is seen through the bind mount" >&2; exit 2 ;;
esac

need_root_user
mkdir -p "$(dirname "$ROOT")" "$OUT"
rm -f "$OUT/skip_reason.txt"
exec 9> "$LOCK"
flock -w 1800 9 || skip "another GUI run holds $LOCK for more than 30 minutes"
trap cleanup EXIT
trap 'exit 130' INT TERM
# A run killed with SIGKILL cannot clean up; we hold the lock, so whatever is left is stale.
kill_root_processes
unmount_stale

ensure_root
[ "$cmd" = root ] && exit 0

ZIP=${1:-}
if [ -z "$ZIP" ]; then
  log "building the extension zip with Blender's builder"
  ZIP=$("$REPO/.venv/bin/python" -m ropemocap_addon package --out "$OUT/dist" | tail -1)
fi
case "$ZIP" in
  "$REPO"/*) ;;
  *) mkdir -p "$OUT/dist"; cp "$ZIP" "$OUT/dist/"; ZIP="$OUT/dist/$(basename "$ZIP")" ;;
esac

SESSION=${ROPEMOCAP_GUI_SESSION:-}
if [ -z "$SESSION" ] && [ "${ROPEMOCAP_GUI_SCENARIO:-addon}" = addon ] \
   && [ -f "$REPO/sample_sessions/jump_rope.csv" ] && [ -f "$REPO/sample_sessions/jump_rope.truth.npz" ]; then
  SESSION="$REPO/sample_sessions/jump_rope.csv"
fi
if [ -z "$SESSION" ] && [ "${ROPEMOCAP_GUI_SCENARIO:-addon}" = addon ]; then
  SESSION="$OUT/session/gui_jump_rope.csv"
  log "writing the GUI test's own session $SESSION (tests/gui/make_session.py)"
  "$REPO/.venv/bin/python" "$HERE/make_session.py" "$SESSION" >/dev/null
fi

mount_into_root -t proc proc "$ROOT/proc"
mount_into_root --bind /dev "$ROOT/dev"
mount_into_root -t tmpfs -o size=2g tmpfs "$ROOT/tmp"
mount_into_root --bind "$REPO" "$ROOT$INNER_REPO"

# minbase has no /etc/mtab; Blender asks for it ("could not get a list of mounted file-systems")
[ -e "$ROOT/etc/mtab" ] || ln -s /proc/self/mounts "$ROOT/etc/mtab"

inner() { echo "$INNER_REPO${1#"$REPO"}"; }
driver_args=(--zip "$(inner "$ZIP")" --out "$(inner "$OUT")" --repo "$INNER_REPO"
             --scenario "${ROPEMOCAP_GUI_SCENARIO:-addon}")
if [ -n "$SESSION" ]; then
  SESSION="$(cd "$(dirname "$SESSION")" && pwd)/$(basename "$SESSION")"
  case "$SESSION" in
    "$REPO"/*) driver_args+=(--session "$(inner "$SESSION")") ;;
    *) echo "gui-harness: ROPEMOCAP_GUI_SESSION must be inside the repo ($REPO)" >&2; exit 2 ;;
  esac
fi
# Scenario "binary-build": no window; the README's `blender --background --python
# tools/blender_build.py -- ...` with this real Blender binary on the jump-rope sample.
if [ "${ROPEMOCAP_GUI_SCENARIO:-addon}" = binary-build ]; then
  rm -f "$OUT/jump_rope.blend" "$OUT/build.log"
  set +e
  chroot "$ROOT" /usr/bin/env -i HOME=/root PATH=/usr/local/bin:/usr/bin:/bin LC_ALL=C.UTF-8 \
    /usr/bin/blender --background --factory-startup --python "$INNER_REPO/tools/blender_build.py" -- \
    "$INNER_REPO/sample_sessions/jump_rope.csv" --init-frame 60 --select-auto \
    --skeleton "$INNER_REPO/sample_sessions/jump_rope.bvh" \
    --out "$(inner "$OUT")/jump_rope.blend" > "$OUT/build.log" 2>&1 9>&- &
  wait $!
  rc=$?
  set -e
  exit $rc
fi
set +e
# In the background + wait: bash runs a trap only once its foreground child has exited, but
# `wait` returns at once on a signal, so Ctrl-C / TERM clean up (kill the root's processes,
# unmount) right away.
chroot "$ROOT" /usr/bin/env -i HOME=/root PATH=/usr/local/bin:/usr/bin:/bin LC_ALL=C.UTF-8 \
  python3 -u "$INNER_REPO/tests/gui/driver.py" "${driver_args[@]}" 9>&- &
wait $!
rc=$?
set -e
# ROPEMOCAP_GUI_DOCS=1: refresh the README's screenshots from a passing run of the add-on scenario.
if [ "$rc" = 0 ] && [ "${ROPEMOCAP_GUI_DOCS:-0}" = 1 ] && [ -f "$OUT/addon_04_tracked_rope.png" ]; then
  cp "$OUT/addon_03_panel_markers_set.png" "$REPO/docs/gui_panel.png"
  cp "$OUT/addon_02_lasso.png" "$REPO/docs/gui_lasso.png"
  cp "$OUT/addon_04_tracked_rope.png" "$REPO/docs/gui_tracked_rope.png"
  if [ -f "$OUT/addon_05_gap_view.png" ]; then cp "$OUT/addon_05_gap_view.png" "$REPO/docs/gui_gap_view.png"; fi
  log "copied the screenshots to docs/ (gui_panel.png, gui_lasso.png, gui_tracked_rope.png, gui_gap_view.png)"
fi
exit $rc
