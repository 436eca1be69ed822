#!/usr/bin/env bash
# Lays out an ament prefix for the ROS 2 package `phantom`, so that `ros2 run phantom <node>`
# finds the executables (PREFIX/lib/phantom/), and the nodes find their params and models
# (PREFIX/share/phantom/{params,models}); the launch file goes to PREFIX/share/phantom/launch.
#
#   deploy/install.sh PREFIX                 build release binaries, then install
#   deploy/install.sh --from-target DIR PREFIX   install binaries already built in DIR
#                                            (e.g. target/debug; what the tests use)
#   deploy/install.sh --target aarch64-unknown-linux-gnu PREFIX
#                                            cross build for the robot (Raspberry Pi, Ubuntu
#                                            24.04 arm64), install, strip, and pack the prefix
#                                            into PREFIX/../phantom-<version>-aarch64.tar.zst
#
# Cross building needs `rustup target add aarch64-unknown-linux-gnu` and the Debian packages
# gcc-aarch64-linux-gnu (linker, and the C compiler zstd-sys builds with) and zstd (archive).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
from=""
target=""
linkable=""
while [ $# -gt 1 ]; do
  case "$1" in
    --from-target) from=$2; linkable=1; shift 2 ;;
    --target) target=$2; shift 2 ;;
    *) break ;;
  esac
done
prefix=${1:?usage: deploy/install.sh [--from-target DIR | --target TRIPLE] PREFIX}
# The robot's nodes (package `phantom`: one per file of nodes/src/bin/, as Cargo finds them, so
# a new task's node is installed without an edit here), installed as one program,
# `phantom_nodes`, with a link per node: every node links the whole stack, so one copy instead
# of seven. And the `phantom` command line (package `phantom_tools`, tools/: doctor,
# self-check, replay on the robot).
nodes=()
for f in "$repo"/nodes/src/bin/*.rs; do nodes+=("$(basename "$f" .rs)"); done
multicall=phantom_nodes
cli=(phantom)
executables=("${cli[@]}" "$multicall")
# The workstation's training binary (`phantom train …`, `phantom eval …` run it): built and
# installed on x86-64, never for the robot, whose package does not train.
training=(phantom-train)
target_dir=${CARGO_TARGET_DIR:-$repo/target}

if [ -n "$target" ]; then
  case "$target" in
    aarch64-unknown-linux-gnu) cross=aarch64-linux-gnu ;;
    *) echo "install.sh: unsupported --target $target (aarch64-unknown-linux-gnu only)" >&2; exit 2 ;;
  esac
  command -v "$cross-gcc" >/dev/null || {
    echo "install.sh: $cross-gcc missing: apt-get install gcc-$cross" >&2; exit 1; }
  # The Debian cross toolchain links the Rust binaries and compiles zstd-sys's C sources;
  # an environment that already names other tools wins.
  export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER:-$cross-gcc}
  export CC_aarch64_unknown_linux_gnu=${CC_aarch64_unknown_linux_gnu:-$cross-gcc}
  export AR_aarch64_unknown_linux_gnu=${AR_aarch64_unknown_linux_gnu:-$cross-ar}
  if [ -z "$from" ]; then
    (cd "$repo" && cargo build --release --locked -p phantom --bin "$multicall" -p phantom_tools --bin phantom --target "$target")
    from="$target_dir/$target/release"
  fi
elif [ -z "$from" ]; then
  (cd "$repo" && cargo build --release --locked -p phantom --bin "$multicall" -p phantom_tools --bin phantom -p phantom_train --bin phantom-train)
  from="$target_dir/release"
fi

mkdir -p "$prefix/lib/phantom" "$prefix/share/phantom" "$prefix/share/ament_index/resource_index/packages" "$prefix/bin"
for exe in "${executables[@]}"; do
  if [ ! -x "$from/$exe" ]; then
    # A folder of binaries someone else built (--from-target) may hold the robot's nodes
    # alone: `cargo test -p phantom` builds its own package, not the tools' command line.
    if [ -n "$linkable" ] && [[ " ${cli[*]} " == *" $exe "* ]]; then
      rm -f "$prefix/lib/phantom/$exe"
      continue
    fi
    echo "install.sh: $from/$exe is missing (build it first)" >&2; exit 1
  fi
  # Native binaries someone else built (the tests' target dir): hard-link when possible, so a
  # test's prefix costs no disk (debug binaries are ~200 MB each). Never for a cross target,
  # whose installed copies are stripped in place below.
  rm -f "$prefix/lib/phantom/$exe"
  if [ -n "$linkable" ] && [ -z "$target" ] && ln "$from/$exe" "$prefix/lib/phantom/$exe" 2>/dev/null; then
    continue
  fi
  install -m 0755 "$from/$exe" "$prefix/lib/phantom/$exe"
done
# `ros2 run phantom <node>` finds the link; the program runs the node the link names.
for node in "${nodes[@]}"; do
  rm -f "$prefix/lib/phantom/$node"
  ln -s "$multicall" "$prefix/lib/phantom/$node"
done
# Training: installed when it was built (always by this script's own host build; with
# --from-target only if that folder has it).
for exe in "${training[@]}"; do
  rm -f "$prefix/lib/phantom/$exe"
  if [ -z "$target" ] && [ -x "$from/$exe" ]; then
    if [ -z "$linkable" ] || ! ln "$from/$exe" "$prefix/lib/phantom/$exe" 2>/dev/null; then
      install -m 0755 "$from/$exe" "$prefix/lib/phantom/$exe"
    fi
  fi
done
if [ -x "$prefix/lib/phantom/phantom" ]; then
  ln -sf ../lib/phantom/phantom "$prefix/bin/phantom"
else
  rm -f "$prefix/bin/phantom"
fi
# The ament index marker: an empty file named after the package.
: > "$prefix/share/ament_index/resource_index/packages/phantom"
install -m 0644 "$repo/nodes/package.xml" "$prefix/share/phantom/package.xml"
rm -rf "$prefix/share/phantom/params" "$prefix/share/phantom/models" "$prefix/share/phantom/launch"
cp -r "$repo/params" "$prefix/share/phantom/params"
mkdir -p "$prefix/share/phantom/models" && cp -r "$repo/models/." "$prefix/share/phantom/models/"
cp -r "$repo/deploy/launch" "$prefix/share/phantom/launch"
# The robot's system files travel with the prefix (deploy/README.md says where they go).
rm -rf "$prefix/share/phantom/systemd" "$prefix/share/phantom/sysctl" "$prefix/share/phantom/fastdds"
cp -r "$repo/deploy/systemd" "$repo/deploy/sysctl" "$repo/deploy/fastdds" "$prefix/share/phantom/"
install -m 0644 "$repo/deploy/README.md" "$prefix/share/phantom/README.md"
# What colcon's local_setup.bash does for this one package, so a prefix laid out here (not by
# colcon) is sourced the same way, e.g. by the systemd unit.
install -m 0644 "$repo/deploy/local_setup.bash" "$prefix/local_setup.bash"

if [ -n "$target" ]; then
  # The robot's SD card and the copy over Wi-Fi: ship stripped binaries (panics still name
  # the function; line numbers are lost).
  for exe in "${executables[@]}"; do
    if [ -f "$prefix/lib/phantom/$exe" ]; then "$cross-strip" "$prefix/lib/phantom/$exe"; fi
  done
  version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$repo/Cargo.toml" | head -1)
  archive="$(cd "$(dirname "$prefix")" && pwd)/phantom-$version-aarch64.tar.zst"
  tar -C "$prefix" --owner=0 --group=0 -cf - . | zstd -q -19 -T0 -f -o "$archive"
  echo "packed $archive ($(du -h "$archive" | cut -f1)); on the robot: sudo mkdir -p /opt/phantom && sudo tar -C /opt/phantom --zstd -xf $(basename "$archive")"
fi
echo "installed phantom into $prefix (source $prefix/local_setup.bash or add it to AMENT_PREFIX_PATH)"
