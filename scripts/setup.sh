#!/usr/bin/env bash
# Puts the repository on PYTHONPATH and, when given a folder of wheels, installs them first: for a machine where
# the packages come as .whl files rather than from a package index. Without a wheel folder it assumes the packages
# are installed (e.g. `make install`, then `. .venv/bin/activate`).
#   usage: scripts/setup.sh [--wheels DIR] [--target DIR]
#          source scripts/setup.sh          (from another script: reads WHEELS and WHEELS_TARGET)
#   --wheels DIR / WHEELS=DIR          install every DIR/*.whl, from that folder only (no package index)
#   --target DIR / WHEELS_TARGET=DIR   install them into DIR (put on PYTHONPATH) instead of the active environment
# Run on its own with --target, it prints the PYTHONPATH line to export.
_sourced=0; [ "${BASH_SOURCE[0]}" != "$0" ] && _sourced=1
_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [ $_sourced = 0 ]; then
  set -u
  while [ $# -gt 0 ]; do
    case $1 in
      --wheels) WHEELS=$2; shift 2 ;;
      --target) WHEELS_TARGET=$2; shift 2 ;;
      -h|--help) grep '^#' "$0" | sed -n '2,9p' | cut -c3-; exit 0 ;;
      *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
  done
fi
_setup() {
  # the card, its driver and the host's CPU in every log: XLA's cache key holds the platform's version, and the
  # compile runs on the host
  if command -v nvidia-smi > /dev/null 2>&1; then
    nvidia-smi --query-gpu=index,name,uuid,driver_version --format=csv,noheader
    grep -m1 '^model name' /proc/cpuinfo 2> /dev/null
  fi
  if [ -n "${WHEELS:-}" ]; then
    if ! ls "$WHEELS"/*.whl > /dev/null 2>&1; then echo "error: no .whl files in $WHEELS" >&2; return 1; fi
    # --no-deps: the folder holds what the machine lacks, and pip would refuse a wheel whose declared
    # dependency it lacks although nothing here imports it (mujoco 4's mujoco-studio viewer)
    if [ -n "${WHEELS_TARGET:-}" ]; then
      python3 -m pip install -q --no-index --no-deps --upgrade --target "$WHEELS_TARGET" "$WHEELS"/*.whl || return 1
    else
      python3 -m pip install -q --no-index --no-deps "$WHEELS"/*.whl || return 1
    fi
  fi
  local path=$_root
  [ -n "${WHEELS_TARGET:-}" ] && path=$(cd "$WHEELS_TARGET" && pwd):$path
  export PYTHONPATH=$path${PYTHONPATH:+:$PYTHONPATH}
  export PYTHONUNBUFFERED=1
}
if [ $_sourced = 1 ]; then
  _setup
else
  _setup || exit 1
  echo "export PYTHONPATH=$PYTHONPATH"
fi
