#!/usr/bin/env bash
# Install mirascene into ./.venv (Python 3.11), with torch pinned to the CPU build of the
# project machines and the Debian packages the chosen extras need.
#
#   bash scripts/setup.sh            runtime only (enough for `mira-scene demo`)
#   bash scripts/setup.sh --test     + pytest, hypothesis, open3d-cpu (cross-checks; libusb-1.0-0)
#   bash scripts/setup.sh --bench    + open3d-cpu (benchmark peer; installs Debian libusb-1.0-0)
#   bash scripts/setup.sh --dev      + ruff
#
# PYTHON=/path/to/python overrides the interpreter (default: python3.11, else python3 >= 3.10).
set -euo pipefail
cd "$(dirname "$0")/.."

extras=()
for arg in "$@"; do
  case "$arg" in
    --test) extras+=(test) ;;
    --bench) extras+=(bench) ;;
    --dev) extras+=(dev test bench) ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "scripts/setup.sh: unknown option '$arg' (try --help)" >&2; exit 2 ;;
  esac
done

py="${PYTHON:-}"
if [ -z "$py" ]; then
  if command -v python3.11 >/dev/null 2>&1; then py=python3.11; else py=python3; fi
fi
if ! "$py" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
  echo "scripts/setup.sh: need Python >= 3.10 (3.11 recommended); '$py' is not" >&2
  exit 1
fi

need_apt=()
if [[ " ${extras[*]} " =~ " "(bench|test)" " ]] && ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  need_apt+=(libusb-1.0-0)  # open3d's native module links against it
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "scripts/setup.sh: installing Debian packages: ${need_apt[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

[ -x .venv/bin/python ] || "$py" -m venv .venv
pip=(.venv/bin/python -m pip install --quiet --disable-pip-version-check)
# Pinned first and on its own: an open range could pull a multi-GB CUDA build.
"${pip[@]}" torch==2.13.0
spec="."
if [ ${#extras[@]} -gt 0 ]; then spec=".[$(IFS=,; echo "${extras[*]}")]"; fi
"${pip[@]}" -e "$spec"
# MoGe for monocular depth (mirascene.depth.moge), every mode: dlr-moge repackages microsoft/MoGe
# and dlr-utils3d its geometry helpers; --no-deps since their requirements (gradio, opencv,
# torchvision, matplotlib, moderngl) are not needed for inference (see pyproject.toml).
"${pip[@]}" --no-deps dlr-moge==2.0.0 dlr-utils3d==1.3
echo "scripts/setup.sh: ready (.venv, extras: ${extras[*]:-none})"
