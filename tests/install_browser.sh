#!/usr/bin/env bash
# Installs Debian's chromium and chromium-driver for the browser tests (`make browser`) when
# either is missing. A package manager that another process holds (an unattended upgrade, a
# parallel `apt-get install`) is waited for, not taken as a failure: apt-get itself waits for
# the dpkg lock (DPkg::Lock::Timeout), and the install is retried every 10 s while apt-get
# reports a held lock, for up to MOBMAN_APT_WAIT seconds in all (default 600).
# Exit 0 when both are installed afterwards; otherwise a warning naming the cause, and exit 1.
set -u
have() { command -v "$1" >/dev/null 2>&1; }
if { have chromium || have chromium-browser || have google-chrome; } && have chromedriver; then
  exit 0
fi
wait_s=${MOBMAN_APT_WAIT:-600}
deadline=$(( $(date +%s) + wait_s ))
sudo=""
if [ "$(id -u)" != 0 ]; then
  if have sudo; then sudo="sudo -n"; else
    echo "warning: not root and no sudo: install chromium and chromium-driver yourself" >&2
    exit 1
  fi
fi
log=$(mktemp)
trap 'rm -f "$log"' EXIT
attempt=1
while :; do
  left=$(( deadline - $(date +%s) ))
  [ "$left" -lt 1 ] && left=1
  if $sudo apt-get -o DPkg::Lock::Timeout="$left" update -qq 2>"$log" &&
     DEBIAN_FRONTEND=noninteractive $sudo apt-get -o DPkg::Lock::Timeout="$left" \
       install -y -qq chromium chromium-driver >/dev/null 2>>"$log"; then
    exit 0
  fi
  # apt-get's messages for a lock another process holds
  if grep -qiE "could not get lock|unable to (acquire|lock)|is another process using it" "$log" &&
     [ "$(date +%s)" -lt "$deadline" ]; then
    echo "the package manager is busy (another apt-get or dpkg holds its lock); retrying in" \
         "10 s (attempt $attempt, for up to ${wait_s} s)" >&2
    attempt=$(( attempt + 1 ))
    sleep 10
    continue
  fi
  cat "$log" >&2
  echo "warning: apt-get could not install chromium chromium-driver (above); the browser" \
       "tests will be skipped" >&2
  exit 1
done
