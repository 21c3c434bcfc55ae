#!/usr/bin/env bash
# Installs blockflow from the build tree, builds the out-of-tree plugin in
# tests/external_plugin against the installed package, and runs a graph that uses it with the
# installed blockflow: with --plugin-path, with the plugin installed into a prefix of its own
# (found through BLOCKFLOW_PLUGIN_PATH), and with it installed into blockflow's tree.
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
# The shipped graphs are installed, and their relative "$schema" finds the installed schema.
graphs=0
while IFS= read -r g; do
  schema=$(sed -n 's/^ *"\$schema": *"\([^"]*\)".*/\1/p' "$g")
  test -n "$schema" || { echo "$g: no \$schema"; exit 1; }
  test -f "$(dirname "$g")/$schema" || { echo "$g: its \$schema $schema is not installed"; exit 1; }
  graphs=$((graphs + 1))
done < <(find "$work/prefix/share/blockflow/graphs" -name '*.json')
test "$graphs" -ge 3 || { echo "only $graphs graphs installed"; exit 1; }
cmp "$work/prefix/share/blockflow/docs/schema/blockflow-graph-1.schema.json" \
  "$src_dir/docs/schema/blockflow-graph-1.schema.json"
env -u BLOCKFLOW_PLUGIN_PATH "$bf" validate "$work/prefix/share/blockflow/graphs/examples/delayed_sine.json" \
  --out "$work/validate" >/dev/null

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

# The plugin's types are in the JSON Schema of a blockflow that loads it.
"$bf" blocks --schema --plugin-path "$work/ext" >"$work/schema.json"
grep -q '"leaky_integrator"' "$work/schema.json" \
  || { echo "blocks --schema --plugin-path does not list leaky_integrator"; exit 1; }

# BLOCKFLOW_PLUGIN_INSTALL_DIR is below the plugin project's own prefix.
cmake --install "$work/ext" --prefix "$work/other" >/dev/null
test -f "$work/other/lib/blockflow/plugins/leaky_integrator.so" \
  || { echo "the plugin is not installed below its own --prefix"; exit 1; }
test ! -e "$work/prefix/lib/blockflow/plugins/leaky_integrator.so" \
  || { echo "the plugin went into blockflow's prefix"; exit 1; }
BLOCKFLOW_PLUGIN_PATH="$work/other/lib/blockflow/plugins" "$bf" run \
  "$src_dir/tests/external_plugin/leaky.json" --out "$work/run_other" --quiet
check "$work/run_other/leak.csv"

cmake --install "$work/ext" --prefix "$work/prefix" >/dev/null
env -u BLOCKFLOW_PLUGIN_PATH "$bf" run "$src_dir/tests/external_plugin/leaky.json" \
  --out "$work/run2" --quiet
check "$work/run2/leak.csv"

# The Python module, where this build has one: installed into the interpreter's layout below
# the prefix, it finds the installed runtime, its plugins and a plugin installed beside them.
if [ -n "${3:-}" ]; then
  core=$(find "$work/prefix" -path '*/blockflow/_core*.so' | head -n 1)
  test -n "$core" || { echo "the Python module is not installed"; exit 1; }
  site=$(dirname "$(dirname "$core")")
  (cd "$work" && env -u BLOCKFLOW_PLUGIN_PATH PYTHONPATH="$site" "$3" - "$src_dir" <<'PY'
import math, sys
import blockflow
assert "/prefix/" in blockflow.__file__, blockflow.__file__
names = {t["name"]: t["origin"] for t in blockflow.blocks()}
assert names["two_step_differentiator"].endswith("two_step_differentiator.so"), names
assert "leaky_integrator" in names, "the plugin installed into blockflow's tree"
r = blockflow.run(sys.argv[1] + "/tests/external_plugin/leaky.json")
y = r.sinks[next(iter(r.sinks))]["leak.y"][-1]
assert abs(y - 1.5 * (1 - math.exp(-4))) < 1e-9, y
PY
  ) || { echo "the installed Python module does not work"; exit 1; }
fi
echo "install test: ok"
