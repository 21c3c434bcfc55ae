#!/usr/bin/env bash
# Installs blockflow from the build tree, builds the out-of-tree plugin in
# tests/external_plugin against the installed package, and runs a graph that uses it with the
# installed blockflow: once with --plugin-path, once with the plugin installed into the tree.
set -euo pipefail
build_dir=$1
src_dir=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cmake --install "$build_dir" --prefix "$work/prefix" >/dev/null
bf="$work/prefix/bin/blockflow"

# The installed blockflow finds its own plugins with no environment variable.
# (Through a file: `blocks | grep -q` can kill blockflow with SIGPIPE, which pipefail reports.)
env -u BLOCKFLOW_PLUGIN_PATH "$bf" blocks >"$work/blocks.txt"
grep -q '^two_step_differentiator ' "$work/blocks.txt" \
  || { echo "installed blockflow does not list two_step_differentiator"; exit 1; }
# The graph format's schema is installed for editors.
test -f "$work/prefix/share/blockflow/blockflow-graph-1.schema.json" \
  || { echo "the schema is not installed"; exit 1; }

# Warning-free with the usual warnings and no flags of blockflow's own: the SDK's headers and the
# documented designated-initialiser registration must stay so.
cmake -S "$src_dir/tests/external_plugin" -B "$work/ext" -DCMAKE_PREFIX_PATH="$work/prefix" \
  -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS="-Wall -Wextra -Werror" >/dev/null
cmake --build "$work/ext" >/dev/null

check() {  # the last row must be t = 2, y = 3/2 (1 - exp(-4))
  awk -F, 'NR == 1 { if ($0 != "t,leak.y") { print "bad header: " $0; exit 1 } }
           END { want = 1.5 * (1 - exp(-4)); d = $2 - want; if (d < 0) d = -d;
                 if ($1 != 2 || d > 1e-9) { print "last row " $0 ", want y = " want; exit 1 } }' "$1"
}

"$bf" run "$src_dir/tests/external_plugin/leaky.json" --plugin-path "$work/ext" \
  --out "$work/run1" --quiet
check "$work/run1/leak.csv"

cmake --install "$work/ext" --prefix "$work/prefix" >/dev/null
env -u BLOCKFLOW_PLUGIN_PATH "$bf" run "$src_dir/tests/external_plugin/leaky.json" \
  --out "$work/run2" --quiet
check "$work/run2/leak.csv"
echo "install test: ok"
