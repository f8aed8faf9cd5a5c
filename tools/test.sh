#!/usr/bin/env bash
# The test command (README, .ci/run): what the tests need, then the venv, then pytest.
# System packages (Debian, as root; nothing happens when they are all installed):
#   chromium, chromium-driver                  the live page's browser test
#   libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0   MuJoCo's offscreen renderer (MUJOCO_GL=egl)
#   debootstrap systemd-container              the unit under a real systemd (tests/test_systemd.py)
#   zsh                                        shell completion (tests/test_completion.py)
# and, from the npm registry, the official Foxglove WebSocket client (tests/foxglove_client).
set -euo pipefail
cd "$(dirname "$0")/.."
PACKAGES=(chromium chromium-driver libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 debootstrap systemd-container zsh)
missing=()
for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    if ! command -v apt-get >/dev/null; then
        echo "tools/test.sh: no apt-get here; install these yourself (the browser and rendering tests need them): ${missing[*]}" >&2
    elif [ "$(id -u)" != 0 ] && ! command -v sudo >/dev/null; then
        echo "tools/test.sh: not root and no sudo; install as root: apt-get install ${missing[*]}" >&2
    else
        SUDO=$([ "$(id -u)" = 0 ] || echo sudo)
        echo "tools/test.sh: installing ${missing[*]}" >&2
        $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq \
            "${missing[@]}" >/dev/null \
            || echo "tools/test.sh: apt-get failed; the browser and rendering tests will fail saying what is missing" >&2
    fi
fi
export MUJOCO_GL="${MUJOCO_GL:-egl}"
if [ ! -d tests/foxglove_client/node_modules ]; then
    npm ci --silent --prefix tests/foxglove_client \
        || echo "tools/test.sh: npm ci failed; the official Foxglove client's test will fail saying so" >&2
fi
python3 -m venv .venv && .venv/bin/pip install -q '.[test]' && .venv/bin/python -m pytest "$@"
