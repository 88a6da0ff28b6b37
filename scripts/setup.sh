#!/usr/bin/env bash
# One idempotent setup step for a fresh Debian/Ubuntu machine: system libraries for headless MuJoCo rendering
# and OpenCV, a TTF font for ultralytics, then .venv with graspfill and its test tools. The default extras
# include `hardware` (ur-rtde, pyrealsense2; pyrealsense2 loads only with the system libusb-1.0-0), because the
# hardware backends' tests run through those real libraries, and `cluster` (Ray), because the tests of campaigns
# and dataset shards on Ray start a local Ray instance. With `dev` it installs Debian's `chromium`: the
# operator console's browser tests drive it with Playwright (no browser is downloaded).
# Needs no network but the package registries (Debian's apt and PyPI). Re-running it changes nothing.
set -euo pipefail
cd "$(dirname "$0")/.."

SYSTEM_PACKAGES=(libegl1 libgl1 libgl1-mesa-dri libopengl0 libglib2.0-0 libosmesa6 fonts-dejavu-core)
EXTRAS="${GRASPFILL_EXTRAS:-dev,service,hardware,console,cluster}"
PYTHON="${PYTHON:-python3.11}"
case ",$EXTRAS," in *,hardware,*) SYSTEM_PACKAGES+=(libusb-1.0-0) ;; esac
case ",$EXTRAS," in *,dev,*) SYSTEM_PACKAGES+=(chromium) ;; esac

say() { printf '\033[1;34m[setup]\033[0m %s\n' "$*" >&2; }

missing=()
if command -v dpkg-query >/dev/null 2>&1; then
  for pkg in "${SYSTEM_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  done
fi
if [ "${#missing[@]}" -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  say "installing system packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  PYTHON=python3
fi
"$PYTHON" - <<'PY'
import sys
if sys.version_info[:2] != (3, 11):
    sys.exit(f"graspfill needs Python 3.11 (torch 2.14.1 wheels); found {sys.version.split()[0]}")
PY

if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  "$PYTHON" -m venv .venv
fi
PIP=(.venv/bin/python -m pip --disable-pip-version-check)
stamp=.venv/.graspfill-setup
want="$(cat pyproject.toml | sha256sum | cut -c1-16)-$EXTRAS"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  say "installing graspfill[$EXTRAS] into .venv (torch is large: a few minutes the first time)"
  "${PIP[@]}" install -q --upgrade pip setuptools wheel
  "${PIP[@]}" install -q -e ".[$EXTRAS]"
  # ultralytics pulls opencv-python (needs a display stack); keep only the headless build of the same version.
  if .venv/bin/python -m pip show -q opencv-python >/dev/null 2>&1; then
    cv_version="$(.venv/bin/python -c 'import importlib.metadata as m; print(m.version("opencv-python-headless"))')"
    "${PIP[@]}" uninstall -q -y opencv-python opencv-python-headless
    "${PIP[@]}" install -q --no-deps "opencv-python-headless==$cv_version"
  fi
  echo "$want" > "$stamp"
fi
.venv/bin/python -c "import graspfill, cv2, mujoco, torch" || { say "import check failed"; exit 1; }
case ",$EXTRAS," in
  *,hardware,*) .venv/bin/python -c "import pyrealsense2, rtde_control, rtde_receive" \
    || { say "hardware drivers do not import (is libusb-1.0-0 installed?)"; exit 1; } ;;
esac
case ",$EXTRAS," in
  *,dev,*) [ -x /usr/bin/chromium ] && .venv/bin/python -c "import playwright.sync_api" \
    || { say "the console's browser tests need /usr/bin/chromium and playwright"; exit 1; } ;;
esac
say "ready: .venv/bin/graspfill --help"
