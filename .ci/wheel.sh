#!/usr/bin/env bash
# The wheel as a user gets it (issue 10, "A wheel that works"):
#   1. build it with build isolation (`pip wheel .`: the build requirements of pyproject.toml in a
#      throwaway environment, the C++ extension compiled against that pin);
#   2. install it into a fresh venv WITHOUT extras (the core a researcher gets with
#      `pip install mobman-pin`: no Dask, pyarrow, pandas, matplotlib; issue 21, point 5);
#   3. from a folder outside the repository (tests/_installed_check.py): load every shipped
#      robot and scenario, check that the compiled engine loads, and run `mobman simulate` on
#      the shipped paper scenario for a short duration, checking the run folder was written;
#      check that the extras' packages are absent and that `mobman campaign` (a shipped
#      campaign file) and `mobman reproduce` exit 1 naming the extra to install.
# The wheel is left in $MOBMAN_WHEEL_DIR (default dist/) for tests/test_packaging.py to reuse
# (.ci/run exports MOBMAN_WHEEL). Usage: bash .ci/wheel.sh
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
PY=${PY:-python3}
OUT=${MOBMAN_WHEEL_DIR:-$REPO/dist}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

make --no-print-directory toolchain

echo "== building the wheel (build isolation)"
t0=$(date +%s)
"$PY" -m venv "$WORK/build-venv"
"$WORK/build-venv/bin/pip" install -q --upgrade pip
mkdir -p "$OUT"
rm -f "$OUT"/mobman_pin-*.whl
"$WORK/build-venv/bin/pip" wheel -q --no-deps -w "$OUT" .
WHEEL=$(ls "$OUT"/mobman_pin-*.whl)
t1=$(date +%s)
echo "built $WHEEL in $((t1 - t0)) s"

echo "== installing it into a fresh venv, without extras"
"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/pip" install -q --upgrade pip
"$WORK/venv/bin/pip" install -q --no-compile "$WHEEL"  # no [campaigns] / [figures]
t2=$(date +%s)
echo "installed in $((t2 - t1)) s"

echo "== using it from outside the repository"
mkdir -p "$WORK/elsewhere"
cd "$WORK/elsewhere"
"$WORK/venv/bin/python" "$REPO/tests/_installed_check.py" --repo "$REPO" --out "$WORK/elsewhere/run"
t3=$(date +%s)
echo "wheel check passed in $((t3 - t0)) s in all ($WHEEL)"
