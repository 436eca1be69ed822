#!/usr/bin/env bash
# The whole test suite, from a fresh machine: installs what the tests need (Debian packages,
# the Python 3.12 venv with the ROS 2 Jazzy wheels and the MCAP readers), then runs every test
# of the workspace. CI runs exactly this (.ci/run).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"

# Debian packages: only those the tests use and the machine lacks.
need=()
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
# tools/tests/aarch64_qemu.rs: cross builds `phantom` for the robot and runs it under qemu.
command -v qemu-aarch64 >/dev/null 2>&1 || need+=(qemu-user)
command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 || need+=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}"
  else
    echo "tests/run.sh: missing Debian packages: ${need[*]} (run as root or install them)" >&2
    exit 1
  fi
fi

# The robot's Rust target (a no-op when present).
if command -v rustup >/dev/null 2>&1 && ! rustup target list --installed | grep -qx aarch64-unknown-linux-gnu; then
  rustup target add aarch64-unknown-linux-gnu
fi

tests/setup_python.sh
export PHANTOM_PYTHON="$repo/.venv/bin/python"

# Each DDS test picks its own ROS_DOMAIN_ID; nothing here may talk on the default domain.
unset ROS_DOMAIN_ID

# A fresh machine builds from scratch, where incremental state only costs disk (0.8 GB) and time.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"

# The build needs several GB under target/ (measured figure in the README); a full disk shows up
# as a linker crash (SIGBUS), so say how much room there is before starting.
echo "tests/run.sh: free disk for target/: $(df -h --output=avail "$repo" | tail -1 | tr -d ' ')" >&2

cargo test --workspace --locked --no-fail-fast "$@"
