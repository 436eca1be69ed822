# Sourced to use a Phantom prefix laid out by deploy/install.sh (what colcon's
# local_setup.bash would do for this one package): `ros2 run phantom ...`, `ros2 launch
# phantom ...` and `phantom` on PATH. Source /opt/ros/jazzy/setup.bash first.
_phantom_prefix=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$_phantom_prefix:"*) ;;
  *) export AMENT_PREFIX_PATH="$_phantom_prefix${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
case ":$PATH:" in
  *":$_phantom_prefix/bin:"*) ;;
  *) export PATH="$_phantom_prefix/bin:$PATH" ;;
esac
unset _phantom_prefix
