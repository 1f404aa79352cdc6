#!/usr/bin/env bash
# Build the project's environment in this checkout: .venv (python3.11), the pinned packages, the
# interface package gait_support_msgs (msg_defs/, built with cmake into the venv prefix) and the
# project itself (editable). Idempotent: each finished step leaves a stamp in .venv/.setup/ holding a
# hash of its inputs, and a second run skips the steps whose inputs did not change.
#
#   bash scripts/setup.sh            # or: make setup
#   PYTHON=/path/to/python3.11 bash scripts/setup.sh
#   SETUP_FORCE=1 bash scripts/setup.sh   # redo every step
#
# Afterwards `.venv/bin/python -c "import gait_support, gait_support_msgs.msg"` works with no
# environment sourced. See ../shared/notes/ros2-from-pypi.md for why each step exists.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMPS="$VENV/.setup"
BUILD="$ROOT/build/msg_defs"
t0=$(date +%s)

say() { printf 'setup: %s\n' "$*"; }
die() { printf 'setup: error: %s\n' "$*" >&2; exit 1; }

# The venv's python must not inherit another venv's ROS bootstrap (it would skip its own
# LD_LIBRARY_PATH set-up and fail to load librcl*.so).
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE PYTHONPATH PYTHONHOME || true

hash_of() {  # hash of the given files' contents and names (missing files hash as absent)
    local f
    for f in "$@"; do
        if [[ -f "$f" ]]; then printf '%s\n' "${f#"$ROOT"/}"; cat "$f"; else printf 'absent %s\n' "$f"; fi
    done | sha256sum | cut -d' ' -f1
}
done_already() { [[ -z "${SETUP_FORCE:-}" && -f "$STAMPS/$1" && "$(cat "$STAMPS/$1")" == "$2" ]]; }
mark_done() { mkdir -p "$STAMPS"; printf '%s\n' "$2" >"$STAMPS/$1"; }

# ---- 1. venv ------------------------------------------------------------------------------------
if [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
    :
else
    PY="${PYTHON:-}"
    if [[ -z "$PY" ]]; then
        for cand in python3.11 /root/.pyenv/versions/3.11*/bin/python3.11 /usr/bin/python3.11; do
            if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import venv, ensurepip' 2>/dev/null; then
                PY="$(command -v "$cand")"; break
            fi
        done
    fi
    [[ -n "$PY" ]] || die "no python3.11 with the venv module found (set PYTHON=/path/to/python3.11)"
    "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || die "$PY is not Python 3.11"
    if [[ -e "$VENV" ]]; then
        say "removing unusable $VENV"; rm -rf "$VENV"
    fi
    say "creating $VENV with $PY"
    "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"

# ---- 2. pinned packages -------------------------------------------------------------------------
h_pip=$(hash_of "$ROOT/requirements.lock" "$ROOT/scripts/lock_filter.py")
if done_already pip "$h_pip"; then
    say "packages: up to date"
else
    say "packages: pip install -r requirements.lock (a few minutes on a fresh venv)"
    # The lock (pip freeze) also names the egg-info inside the ROS wheels (rclpy==..., std_msgs==...),
    # which no index has: leave those to their ros-* wheels.
    mkdir -p "$ROOT/build"
    "$VPY" "$ROOT/scripts/lock_filter.py" "$ROOT/requirements.lock" >"$ROOT/build/requirements.pip.txt"
    "$VPY" -m pip install --disable-pip-version-check -q -r "$ROOT/build/requirements.pip.txt"
    rm -f "$STAMPS/cmake-exports" "$STAMPS/msgs"  # reinstalled wheels bring their broken exports back
    mark_done pip "$h_pip"
fi

# ---- 3. CMake export path rewrite ---------------------------------------------------------------
h_fix=$(hash_of "$ROOT/scripts/fix_cmake_exports.py" "$STAMPS/pip")
if done_already cmake-exports "$h_fix"; then
    say "cmake exports: already rewritten"
else
    "$VPY" "$ROOT/scripts/fix_cmake_exports.py" "$VENV"
    mark_done cmake-exports "$h_fix"
fi

# ---- 4. interface package gait_support_msgs ------------------------------------------------------
mapfile -t msg_inputs < <(find "$ROOT/msg_defs" -type f \( -name '*.msg' -o -name 'CMakeLists.txt' -o -name 'package.xml' \) | LC_ALL=C sort)
h_msgs=$(hash_of "${msg_inputs[@]}" "$STAMPS/cmake-exports")
if done_already msgs "$h_msgs" && "$VPY" -c 'import gait_support_msgs.msg' 2>/dev/null; then
    say "gait_support_msgs: up to date"
else
    command -v cmake >/dev/null || die "cmake not found (Debian: apt-get install cmake g++ make)"
    say "gait_support_msgs: cmake build into $VENV"
    rm -rf "$BUILD"
    log="$ROOT/build/msg_defs.log"
    mkdir -p "$ROOT/build"
    if ! (
        export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
        cmake -S "$ROOT/msg_defs" -B "$BUILD" \
            -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
            -DPython3_EXECUTABLE="$VPY" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release &&
        cmake --build "$BUILD" -j"$(nproc 2>/dev/null || echo 2)" &&
        cmake --install "$BUILD"
    ) >"$log" 2>&1; then
        tail -n 40 "$log" >&2
        die "building msg_defs failed; full log: $log"
    fi
    "$VPY" -c 'import gait_support_msgs.msg' || die "gait_support_msgs built but does not import"
    mark_done msgs "$h_msgs"
fi

# ---- 5. the project, editable -------------------------------------------------------------------
h_proj=$(hash_of "$ROOT/setup.py" "$ROOT/package.xml" "$ROOT/setup.cfg" "$ROOT/pyproject.toml" "$STAMPS/pip")
if done_already project "$h_proj" && "$VPY" -c 'import gait_support' 2>/dev/null; then
    say "gait_support: up to date"
else
    say "gait_support: pip install -e ."
    mkdir -p "$ROOT/build"
    if ! (cd "$ROOT" && "$VPY" -m pip install --disable-pip-version-check -q --no-deps -e .) \
            >"$ROOT/build/pip-install-e.log" 2>&1; then
        tail -n 30 "$ROOT/build/pip-install-e.log" >&2
        die "pip install -e . failed; full log: $ROOT/build/pip-install-e.log"
    fi
    mark_done project "$h_proj"
fi

# ---- 6. ROS share files ---------------------------------------------------------------------------
# An editable install does not install setup.py's data_files; link what colcon --symlink-install would
# (ament index marker, package.xml, config/, launch/) so ament_index and the installed-share fallbacks
# find them. Links to directories stay current as files are added. Cheap, so done every run.
SHARE="$VENV/share/gait_support"
mkdir -p "$SHARE" "$VENV/share/ament_index/resource_index/packages"
ln -sfn "$ROOT/resource/gait_support" "$VENV/share/ament_index/resource_index/packages/gait_support"
ln -sfn "$ROOT/package.xml" "$SHARE/package.xml"
ln -sfn "$ROOT/config" "$SHARE/config"
ln -sfn "$ROOT/launch" "$SHARE/launch"

"$VPY" -c 'import gait_support, gait_support_msgs.msg' || die "import check failed"
say "done in $(( $(date +%s) - t0 )) s; python: $VPY"

# ---- optional: software Vulkan for Rerun's headless viewer (tests/test_view.py screenshots) -------
# Debian mesa-vulkan-drivers (lavapipe). Only as root with apt-get (CI); skipped when installed, or
# with GAIT_SUPPORT_SKIP_VIEWER_DEPS=1; a failure only warns (the screenshot test then skips).
if [[ -z "${GAIT_SUPPORT_SKIP_VIEWER_DEPS:-}" ]] && ! dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; then
    if [[ "$(id -u)" == 0 ]] && command -v apt-get >/dev/null; then
        say "viewer deps: apt-get install mesa-vulkan-drivers"
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers; } >/dev/null 2>&1 \
            || say "warning: mesa-vulkan-drivers not installed (headless viewer test will skip)"
    else
        say "viewer deps: mesa-vulkan-drivers missing (not root: headless viewer test will skip)"
    fi
fi
