#!/usr/bin/env bash
# Rebuild leaderboards/measured.json from the finished state-SAC run records under results/state-sac
# and regenerate docs/measured.md from it: the per-seed scores, what of the planned grid is done, the
# rendered table, and the comparison with both published State SAC sets (CURL's and DrQ's).
#
#   scripts/build_measured.sh
#
# Unfinished runs (still running, or being extended to 500k) are skipped and listed by `build`; the
# entries they had stay in measured.json until they finish (`--replace` swaps whole entries only for
# the agent, task and budget cells that the finished runs give).
set -euo pipefail
cd "$(dirname "$0")/.."
bench=.venv/bin/pisac-bench
python=.venv/bin/python
[[ -x "$bench" ]] || bench=pisac-bench
[[ -x "$python" ]] || python=python
board=leaderboards/measured.json
doc=docs/measured.md
"$bench" leaderboard build results/state-sac -o "$board" --skip-refused --replace
"$bench" leaderboard validate "$board"
tmp="$(mktemp "$doc.XXXXXX")"
trap 'rm -f "$tmp"' EXIT
{
    "$python" - "$board" <<'PY'
import json, sys
from pisac_bench.leaderboards.render import PLANET_TASKS
entries = json.load(open(sys.argv[1]))["entries"]
seeds = {(e["task"], e["budget_env_steps"]): len(e["scores"]) for e in entries}
planned = [(t, 100_000, 5) for t in PLANET_TASKS]
planned += [(t, 500_000, 3) for t in ("reacher-easy", "ball_in_cup-catch")]
missing = [f"{t} at {b // 1000}k ({seeds.get((t, b), 0)} of {n} seeds)"
           for t, b, n in planned if seeds.get((t, b), 0) < n]
print("# Measured state-SAC entries\n")
print("Written by `scripts/build_measured.sh` from the finished run records in `results/state-sac/`")
print("(`leaderboards/measured.json`); the runs are made by the sweep commands of")
print("[reproducing.md](reproducing.md). The planned grid: 5 seeds on each of the six PlaNet tasks at")
print("100k env steps, and 3 seeds on reacher-easy and ball_in_cup-catch at 500k.\n")
print("Still missing: " + "; ".join(missing) + "." if missing else "The grid is complete.")
PY
    echo
    "$bench" leaderboard render "$board" --per-seed | sed -e '1,2d' -e 's/^## /### /'
    for baseline in "State SAC" "SAC State"; do
        echo
        "$bench" leaderboard compare "$board" --with leaderboards/reference.json --agent state-sac \
            --baseline "$baseline" | sed 's/^## /### /'
    done
} > "$tmp"
mv "$tmp" "$doc"
trap - EXIT
echo "wrote $board and $doc"
