# Environment of the project's tools: the venv as a ROS prefix plus the colcon install in
# ros_ws/install (merged). Sourced by ./pkm and the Makefile; safe to source by hand:
#   source scripts/env.sh
# The source tree of pkm_controller comes first on PYTHONPATH so that edits take effect
# without a rebuild; colcon's install still provides pkm_interfaces and the share/ files.
PKM_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export PKM_ROOT
export VIRTUAL_ENV="$PKM_ROOT/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$PKM_ROOT/ros_ws/install:$VIRTUAL_ENV"
_pkm_site="$PKM_ROOT/ros_ws/install/lib/python3.11/site-packages"
export PYTHONPATH="$PKM_ROOT/src/pkm_controller:$_pkm_site${PYTHONPATH:+:$PYTHONPATH}"
# What the wheels' .pth would compute on every interpreter start (and re-exec for): set it once.
_pkm_ld="$PKM_ROOT/ros_ws/install/lib:$VIRTUAL_ENV/lib"
for _d in "$VIRTUAL_ENV"/lib/python3.11/site-packages/ros_*.libs; do
  [ -d "$_d" ] && _pkm_ld="$_pkm_ld:$_d"
done
export LD_LIBRARY_PATH="$_pkm_ld${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
# Discovery stays on this host unless the user chose otherwise (SUBNET for a machine split over
# hosts, or their own ROS_STATIC_PEERS): a machine controller does not go onto the network by default.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Fast DDS announces each participant every 0.2 s instead of 3 s, so that a new client finds the
# machine in under a second (config/fastdds_discovery.xml says what was measured); a profile of
# the user's own wins.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$PKM_ROOT/src/pkm_controller/config/fastdds_discovery.xml}"
unset _pkm_site _pkm_ld _d
