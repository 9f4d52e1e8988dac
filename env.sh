# Source me:  . ./env.sh
# Puts the built workspace (install/), the venv and the peltier-chamber CLI in this shell.
_pc_root=$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)
_pc_site=lib/python3.11/site-packages
export VIRTUAL_ENV="$_pc_root/.venv"
export PATH="$_pc_root/install/peltier_chamber/bin:$_pc_root/install/peltier_chamber/lib/peltier_chamber:$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$_pc_root/install/peltier_chamber:$_pc_root/install/peltier_chamber_msgs:$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PYTHONPATH="$_pc_root:$_pc_root/build/peltier_chamber:$_pc_root/install/peltier_chamber_msgs/$_pc_site:$_pc_root/install/peltier_chamber/$_pc_site${PYTHONPATH:+:$PYTHONPATH}"
export LD_LIBRARY_PATH="$_pc_root/install/peltier_chamber_msgs/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
unset _pc_site
