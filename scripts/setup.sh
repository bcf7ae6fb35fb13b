#!/usr/bin/env bash
# Install mirascene (editable, with the chosen extras) into ./.venv: torch==2.13.0 first (pip's
# configured index decides CPU or CUDA build; the project machines' gives the CPU one), then the
# package with every dependency held to the tested versions of constraints.txt, then MoGe
# (requirements/moge.txt, without its declared requirements).
#
#   bash scripts/setup.sh            runtime only (enough for `mira-scene demo`)
#   bash scripts/setup.sh --test     + pytest, hypothesis, open3d-cpu, pot (cross-check peers),
#                                      viser, mujoco, coacd, and Debian's chromium (browser tests)
#   bash scripts/setup.sh --bench    + open3d-cpu (benchmark peer)
#   bash scripts/setup.sh --dev      + ruff, and all of --test and --bench
#   bash scripts/setup.sh --viewer   + viser (mira-scene view);  --physics  + mujoco, coacd
#   bash scripts/setup.sh --moge     + opencv-python-headless (what MoGe's helpers import)
# NO_CONSTRAINTS=1 installs the newest allowed versions instead of constraints.txt's.
# --test, --bench, --dev apt-get install libusb-1.0-0 (open3d needs it) when ldconfig lacks it,
# and --test / --dev Debian's chromium when no chromium is on PATH.
# PYTHON=/path/to/python overrides the interpreter (default: python3.11, else python3 >= 3.10).
set -euo pipefail
cd "$(dirname "$0")/.."

extras=()
for arg in "$@"; do
  case "$arg" in
    --test) extras+=(test) ;;
    --bench) extras+=(bench) ;;
    --viewer) extras+=(viewer) ;;
    --physics) extras+=(physics) ;;
    --moge) extras+=(moge) ;;
    --dev) extras+=(dev test bench moge) ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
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
if [[ " ${extras[*]} " =~ " test " ]] && ! command -v chromium >/dev/null 2>&1; then
  need_apt+=(chromium)  # the viewer's browser test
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
# Pinned and on its own first, so that `-e .` (torch>=2.2) keeps it; the pin fixes the version,
# not the build (PyPI's Linux wheel is the multi-GB CUDA one; the configured index decides).
"${pip[@]}" torch==2.13.0
spec="."
if [ ${#extras[@]} -gt 0 ]; then spec=".[$(IFS=,; echo "${extras[*]}")]"; fi
constraints=()
[ "${NO_CONSTRAINTS:-0}" = 1 ] || constraints=(-c constraints.txt)
"${pip[@]}" "${constraints[@]}" -e "$spec"
# MoGe (mirascene.depth.moge): see requirements/moge.txt for why --no-deps.
"${pip[@]}" --no-deps -r requirements/moge.txt
echo "scripts/setup.sh: ready (.venv, extras: ${extras[*]:-none})"
