#!/usr/bin/env bash
# Instructions per control cycle, x86-64 (valgrind callgrind) and aarch64 (qemu-aarch64 and
# the counting plugin, count_insns.sh), and what they are on a Cortex-A53 at 1.2 GHz with an
# IPC of 0.5–1 at 10 Hz: the README's table ("On the robot"), printed from the counts.
#
#   deploy/qemu/cycle_table.sh [N]     (from the checkout; N cycles, default 20)
#
# Builds the `cycles` example (nodes/examples/cycles.rs) in release for this machine and for
# aarch64-unknown-linux-gnu (the environment of deploy/install.sh --target), then counts the
# totals of `cycles 0` and `cycles N` for each model; a cycle is their difference over N.
# PHANTOM_FIGURE_BUDGET=small counts N = 2.
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
n=${1:-20}
[ "${PHANTOM_FIGURE_BUDGET:-}" = small ] && n=2
triple=aarch64-unknown-linux-gnu
target_dir=${CARGO_TARGET_DIR:-$repo/target}
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER:-aarch64-linux-gnu-gcc}
export CC_aarch64_unknown_linux_gnu=${CC_aarch64_unknown_linux_gnu:-aarch64-linux-gnu-gcc}
export AR_aarch64_unknown_linux_gnu=${AR_aarch64_unknown_linux_gnu:-aarch64-linux-gnu-ar}
for tool in valgrind qemu-aarch64 aarch64-linux-gnu-gcc; do
  command -v "$tool" >/dev/null || { echo "cycle_table.sh: $tool missing" >&2; exit 1; }
done
(cd "$repo" && cargo build -q --release --locked -p phantom --example cycles \
  && cargo build -q --release --locked -p phantom --example cycles --target "$triple") >&2
x86="$target_dir/release/examples/cycles"
arm="$target_dir/$triple/release/examples/cycles"

# Total instructions of `cycles C ARGS…` on this machine.
x86_total() {
  local out
  out=$(cd "$repo" && valgrind --tool=callgrind --callgrind-out-file=/dev/null "$x86" "$@" 2>&1 >/dev/null)
  sed -n 's/.*Collected : \([0-9]*\).*/\1/p' <<<"$out"
}
# The same under qemu-aarch64 (count_insns.sh's line: "cycles 0: A instructions; cycles N: B; …").
arm_totals() {
  (cd "$repo" && deploy/qemu/count_insns.sh "$arm" "$n" "$@")
}
thousands() { sed ':a;s/\B[0-9]\{3\}\>/,&/;ta' <<<"$1"; }

echo "| | x86-64, \`valgrind --tool=callgrind\` | aarch64, \`deploy/qemu/count_insns.sh\` (qemu-aarch64 TCG plugin) | Cortex-A53 1.2 GHz, IPC 0.5–1, at 10 Hz |"
echo "|---|---|---|---|"
while IFS='|' read -r label args; do
  # shellcheck disable=SC2086 # the row's arguments split on purpose
  a=$(x86_total 0 $args); b=$(x86_total "$n" $args)
  # shellcheck disable=SC2086
  line=$(arm_totals $args)
  c=$(sed -n 's/^cycles 0: \([0-9]*\) instructions.*/\1/p' <<<"$line")
  d=$(sed -n 's/.*cycles [0-9]*: \([0-9]*\); per cycle.*/\1/p' <<<"$line")
  awk -v label="$label" -v a="$a" -v b="$b" -v c="$c" -v d="$d" -v n="$n" \
    -v sa="$(thousands "$b")" -v sb="$(thousands "$a")" \
    -v sc="$(thousands "$d")" -v sd="$(thousands "$c")" 'BEGIN {
    x = (b - a) / n / 1e6; y = (d - c) / n / 1e6
    lo = y / 1.2; hi = y / 0.6          # ms at IPC 1 and 0.5; at 10 Hz also % of a core
    ipc = y / 6.0                        # the IPC at which a cycle is 5 ms: 5 % of a core
    goal = hi <= 5 ? "met" : sprintf("met only at IPC ≥ %.2f", ipc)
    printf "| %s | (%s − %s) / %d = %.2f M | (%s − %s) / %d = **%.2f M** | %.1f–%.1f ms, **%.1f–%.1f %% of a core** (goal 5 %%: %s) |\n", \
      label, sa, sb, n, x, sc, sd, n, y, lo, hi, lo, hi, goal
  }'
done <<'ROWS'
LPC-Occupancy, 3 × 24 × 24 (`cycles N --bundled`)|--bundled
Phantom, the default, 3 × 24 × 24 (`cycles N --bundled models/phantom`)|--bundled models/phantom
3 × 64 × 64 fixture, 12288-256-256-8 encoder (`cycles N`)|
ROWS
