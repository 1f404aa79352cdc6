#!/usr/bin/env bash
# ROS 2 environment for gait_support in a shell: loopback-only Fast DDS, domain, log dir.
# The same variables as gait_support.rosenv.ros_environment().
#
#   . scripts/ros_env.sh                       # in bash/zsh: set them in this shell (+ .venv/bin on PATH)
#   scripts/ros_env.sh CMD [ARGS...]           # run one command with them
#   ROS_DOMAIN_ID=17 . scripts/ros_env.sh      # a domain of your own (default: keep, else 0)
#
# Nothing else needs sourcing: the ROS 2 wheels in .venv find their libraries themselves.

if [ -n "${BASH_SOURCE:-}" ]; then
    _gs_here="${BASH_SOURCE[0]}"
elif [ -n "${ZSH_VERSION:-}" ]; then
    _gs_here="${(%):-%x}"
else
    _gs_here="$0"
fi
_gs_root="$(cd "$(dirname "$_gs_here")/.." && pwd)"

export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export FASTDDS_DEFAULT_PROFILES_FILE="$_gs_root/config/fastdds_localhost.xml"
export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-${ROS_HOME:-$HOME/.ros}/log}"
# A bootstrap mark inherited from another Python would stop this venv's Python from setting its
# own LD_LIBRARY_PATH (librcl*.so then fails to load): let each venv Python bootstrap itself.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
case ":$PATH:" in
    *":$_gs_root/.venv/bin:"*) ;;
    *) export PATH="$_gs_root/.venv/bin:$PATH" ;;
esac
unset _gs_here _gs_root

# Executed (not sourced) with a command: run it in this environment.
if [ -n "${BASH_SOURCE:-}" ] && [ "${BASH_SOURCE[0]}" = "$0" ] && [ "$#" -gt 0 ]; then
    exec "$@"
fi
