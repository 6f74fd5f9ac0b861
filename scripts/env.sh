# Source this file to get the built workspace, its Python packages and a `ros2` command:
#
#   source scripts/env.sh
#
# Safe to source more than once and from any folder. Run scripts/setup.sh first.
_g2p_repo="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
if [ ! -x "$_g2p_repo/.venv/bin/python" ] || [ ! -f "$_g2p_repo/install/setup.bash" ]; then
  echo "[env] the workspace is not set up yet: run $_g2p_repo/scripts/setup.sh" >&2
  return 1 2>/dev/null || exit 1
fi
if [ -f /opt/ros/jazzy/setup.bash ]; then
  # shellcheck disable=SC1091
  source /opt/ros/jazzy/setup.bash
else
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$_g2p_repo/.venv:"*) ;;
    *) export AMENT_PREFIX_PATH="$_g2p_repo/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
fi
# shellcheck disable=SC1091
source "$_g2p_repo/.venv/bin/activate"
# shellcheck disable=SC1091
source "$_g2p_repo/install/setup.bash"
# Keep discovery on this machine unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export G2P_REPO="$_g2p_repo"
unset _g2p_repo
