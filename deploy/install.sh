#!/usr/bin/env bash
# Lays out an ament prefix for the ROS 2 package `phantom`, so that `ros2 run phantom <node>`
# finds the executables (PREFIX/lib/phantom/), and the nodes find their params and models
# (PREFIX/share/phantom/{params,models}).
#
#   deploy/install.sh PREFIX                 build release binaries, then install
#   deploy/install.sh --from-target DIR PREFIX   install binaries already built in DIR
#                                            (e.g. target/debug; what the tests use)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
from=""
if [ "${1:-}" = "--from-target" ]; then from=$2; shift 2; fi
prefix=${1:?usage: deploy/install.sh [--from-target DIR] PREFIX}
executables=(phantom under_canopy row_change waypoint record)

if [ -z "$from" ]; then
  (cd "$repo" && cargo build --release --locked -p phantom --bins)
  from="$repo/target/release"
fi
mkdir -p "$prefix/lib/phantom" "$prefix/share/phantom" "$prefix/share/ament_index/resource_index/packages" "$prefix/bin"
for exe in "${executables[@]}"; do
  [ -x "$from/$exe" ] || { echo "install.sh: $from/$exe is missing (build it first)" >&2; exit 1; }
  install -m 0755 "$from/$exe" "$prefix/lib/phantom/$exe"
done
ln -sf ../lib/phantom/phantom "$prefix/bin/phantom"
# The ament index marker: an empty file named after the package.
: > "$prefix/share/ament_index/resource_index/packages/phantom"
install -m 0644 "$repo/deploy/package.xml" "$prefix/share/phantom/package.xml"
rm -rf "$prefix/share/phantom/params" "$prefix/share/phantom/models"
cp -r "$repo/params" "$prefix/share/phantom/params"
cp -r "$repo/models" "$prefix/share/phantom/models"
echo "installed phantom into $prefix (source $prefix/... or add it to AMENT_PREFIX_PATH)"
