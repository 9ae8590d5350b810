# shellcheck shell=bash
# Helpers for scripts/setup.sh (sourced; tests/stack/test_setup.py drives them with fakes).

need_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

# apt_get ARGS...: apt-get, waiting (bounded) while another apt or dpkg run holds the package
# lock, as unattended-upgrades does on a fresh machine. Says once that it waits; its own output
# only on failure. GREENTWIN_APT_LOCK_WAIT_S (default 600) bounds the wait.
apt_get() {
  local wait_s=${GREENTWIN_APT_LOCK_WAIT_S:-600} retry_s=${GREENTWIN_APT_RETRY_S:-5}
  local start out rc said=""
  start=$(date +%s)
  while :; do
    rc=0
    out=$(DEBIAN_FRONTEND=noninteractive need_root apt-get -o DPkg::Lock::Timeout=10 "$@" 2>&1) || rc=$?
    [ "$rc" -eq 0 ] && return 0
    if grep -qiE 'could not (get|open) lock|unable to (acquire|lock)|another process' <<<"$out"; then
      if [ $(( $(date +%s) - start )) -lt "$wait_s" ]; then
        [ -n "$said" ] || echo "setup: another apt/dpkg run holds the package lock; waiting for it (up to ${wait_s} s)"
        said=1
        sleep "$retry_s"
        continue
      fi
      echo "setup: the package lock is still held after ${wait_s} s (see: ps aux | grep -E 'apt|dpkg'); try again when that run ends" >&2
    fi
    printf '%s\n' "$out" >&2
    return "$rc"
  done
}

# quiet LOG CMD...: CMD's output goes to LOG; shown (its last 40 lines) only when CMD fails.
quiet() {
  local log=$1 rc=0
  shift
  mkdir -p "$(dirname "$log")"
  "$@" >"$log" 2>&1 || rc=$?
  if [ "$rc" -ne 0 ]; then
    echo "setup: failed ($rc): $* — last lines of $log:" >&2
    tail -n 40 "$log" >&2
  fi
  return "$rc"
}
