#!/usr/bin/env bash
# Mutation testing of one engine module against the tests that cover it (mutmut).
#   bash scripts/mutation.sh app/engine/stability/bmax.py [TEST_PATH ...]
# Without TEST_PATHs the tests are those of the module's part (tests/engine/<part>/) plus
# the engine-wide tests in tests/engine/*.py. The run happens in a temporary copy of the
# tracked files (mutmut writes a mutants/ folder), prints the score (killed / reached
# mutants, counting timeouts as killed) and the surviving mutants with their diffs, and
# leaves the copy's path for `mutmut show`. Not part of scripts/test.sh: it takes minutes
# to an hour per module. The scores go in docs/testing.md.
# Environment: MUTATION_CHILDREN (default: number of cores); MUTATION_NAMES, space-separated
# mutant-name globs (e.g. "app.engine.stability.rootlocus.x__sweep__mutmut_*") to run only
# those mutants, so a large module can be run function by function in separate copies. The copy is kept (survivors.txt,
# mutants/) for `mutmut show` and scripts/mutation_recheck.py; remove it when done.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [ $# -lt 1 ]; then
    echo "usage: bash scripts/mutation.sh app/engine/<part>/<module>.py [TEST_PATH ...]" >&2
    exit 2
fi
module="$1"; shift
case "$module" in
    app/engine/*.py) ;;
    *) echo "mutation.sh: MODULE must be a file under app/engine/, got $module" >&2; exit 2;;
esac
[ -f "$module" ] || { echo "mutation.sh: no such file $module" >&2; exit 2; }
if [ $# -gt 0 ]; then
    tests=("$@")
else
    part="$(echo "$module" | cut -d/ -f3)"
    if [ -d "tests/engine/$part" ]; then tests=("tests/engine/$part" tests/engine/test_*.py); else tests=(tests/engine); fi
fi
source scripts/_venv.sh
ensure_venv
venv="$(pwd)/.venv"
work="$(mktemp -d "${TMPDIR:-/tmp}/hilstab-mutation.XXXXXX")"
git ls-files -z | xargs -0 -I{} cp --parents {} "$work"/
cd "$work"
"$venv/bin/python" - "$module" "${tests[@]}" <<'PY'
import json, pathlib, re, sys
module, tests = sys.argv[1], sys.argv[2:]
p = pathlib.Path("pyproject.toml")
s = p.read_text()
extra = (f"only_mutate = {json.dumps([module])}\n"
         f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n")
s = s.replace("[tool.mutmut]\n", "[tool.mutmut]\n" + extra, 1)
p.write_text(s)
PY
echo "== mutmut on $module against ${tests[*]} (copy in $work)" >&2
read -r -a names <<< "${MUTATION_NAMES:-}"
"$venv/bin/mutmut" run --max-children "${MUTATION_CHILDREN:-$(nproc)}" "${names[@]}" >/dev/null 2>mutmut.log || true
"$venv/bin/mutmut" results --all true > results.txt 2>/dev/null || "$venv/bin/mutmut" results > results.txt
"$venv/bin/python" - <<'PY'
import collections, pathlib, re
lines = [line.strip() for line in pathlib.Path("results.txt").read_text().splitlines() if ":" in line]
status = collections.Counter()
survivors = []
for line in lines:
    name, _, st = line.rpartition(":")
    st = st.strip()
    status[st] += 1
    if st == "survived":
        survivors.append(name.strip())
killed = status["killed"] + status["timeout"]
reached = killed + status["survived"]
print("status counts:", dict(status))
if reached:
    print(f"score: {killed}/{reached} reached mutants killed = {100.0 * killed / reached:.1f} %"
          f" (not covered by the tests: {status['no tests']})")
else:
    print("score: no mutant was reached (see mutmut.log)")
pathlib.Path("survivors.txt").write_text("\n".join(survivors) + ("\n" if survivors else ""))
PY
if [ -s survivors.txt ]; then
    echo "== survivors (full diff: cd $work && $venv/bin/mutmut show NAME)"
    # the diffs from the mutated module in one process (mutmut show costs seconds per mutant)
    "$venv/bin/python" - "mutants/$module" survivors.txt <<'PY'
import ast, difflib, re, sys
lines = open(sys.argv[1]).read().splitlines()
tree = ast.parse("\n".join(lines))
nodes = [n for t in tree.body for n in ([t] + (t.body if isinstance(t, ast.ClassDef) else []))]
funcs = {n.name: lines[n.lineno - 1:n.end_lineno] for n in nodes
         if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
for name in open(sys.argv[2]).read().split():
    short = name.rsplit(".", 1)[-1]
    base = re.sub(r"__mutmut_\d+$", "", short)
    orig, mut = funcs.get(base + "__mutmut_orig"), funcs.get(short)
    print("---", name)
    if orig is None or mut is None:
        print("    (diff not found; use mutmut show)")
        continue
    mut = [mut[0].replace(short, base + "__mutmut_orig", 1)] + mut[1:]
    for line in difflib.unified_diff(orig, mut, lineterm="", n=0):
        if not line.startswith(("---", "+++", "@@")):
            print("   ", line)
PY
fi
echo "(the copy $work is kept for mutmut show and scripts/mutation_recheck.py; remove it when done)" >&2
