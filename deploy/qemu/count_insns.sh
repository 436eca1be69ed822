#!/bin/sh
# Guest instructions per control cycle of the aarch64 `cycles` example, under qemu-aarch64:
# the totals of `cycles 0` and `cycles N` (same setup), their difference over N.
#
#   deploy/qemu/count_insns.sh CYCLES_BIN [N [--bundled [MODEL_DIR]]]
#
# CYCLES_BIN is the cross-built example, e.g. target/aarch64-unknown-linux-gnu/release/examples/cycles
# (cargo build --release -p phantom --example cycles --target aarch64-unknown-linux-gnu, with the
# environment of deploy/install.sh --target). The counting plugin (insn_count.c beside this
# script) is compiled on first use. TCG counts what the program executes, not how fast an A53
# runs it: the cycles per instruction are an assumption stated with the result.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
bin=${1:?usage: count_insns.sh CYCLES_BIN [N [--bundled [MODEL_DIR]]]}
n=${2:-20}
shift $(( $# < 2 ? $# : 2 ))
plugin=${TMPDIR:-/tmp}/phantom-insn_count.so
[ "$plugin" -nt "$here/insn_count.c" ] || gcc -shared -fPIC -O2 -o "$plugin" "$here/insn_count.c"
count() {
  cycles=$1
  shift
  log=$(mktemp)
  qemu-aarch64 -L /usr/aarch64-linux-gnu -plugin "$plugin" -d plugin -D "$log" "$bin" "$cycles" "$@" >/dev/null
  sed -n 's/^insns: //p' "$log"
  rm -f "$log"
}
a=$(count 0 "$@")
b=$(count "$n" "$@")
echo "cycles 0: $a instructions; cycles $n: $b; per cycle: $(( (b - a) / n ))"
