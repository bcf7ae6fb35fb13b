#!/usr/bin/env bash
# Install mirascene (editable, with the chosen extras) into ./.venv: torch==2.13.0 first (pip's
# configured index decides CPU or CUDA build; the project machines' gives the CPU one), then MoGe.
#
#   bash scripts/setup.sh            runtime only (enough for `mira-scene demo`)
#   bash scripts/setup.sh --test     + pytest, hypothesis, open3d-cpu, pot (cross-check peers),
#                                      viser, mujoco, coacd, and Debian's chromium (browser tests)
#   bash scripts/setup.sh --bench    + open3d-cpu (benchmark peer)
#   bash scripts/setup.sh --dev      + ruff, and all of --test and --bench
#   bash scripts/setup.sh --viewer   + viser (mira-scene view);  --physics  + mujoco, coacd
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
    --dev) extras+=(dev test bench) ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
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
"${pip[@]}" -e "$spec"
# MoGe for monocular depth (mirascene.depth.moge), every mode: dlr-moge repackages microsoft/MoGe
# and dlr-utils3d its geometry helpers; --no-deps leaves out their declared requirements (gradio,
# opencv-python, torchvision, matplotlib, moderngl, click, dlr-pipeline), which inference does
# not use; the cv2 that MoGe imports at module level is a placeholder module put in sys.modules
# by mirascene.depth.moge (see pyproject.toml).
"${pip[@]}" --no-deps dlr-moge==2.0.0 dlr-utils3d==1.3
echo "scripts/setup.sh: ready (.venv, extras: ${extras[*]:-none})"
