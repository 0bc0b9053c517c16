#!/usr/bin/env bash
# The default test tier of two revisions, one after the other, each in a fresh clone with
# its own venv (issue 19's "default test tier 2x faster"; a benchmark, not a test).
#
#     benchmarks/compare_tiers.sh OLD [NEW]      (NEW: HEAD)
#
# Clones this repository twice into a temporary folder (kept, its path printed), installs
# each clone with its own Makefile (`make .venv/.installed`: venv, pip install -e .[test]),
# then runs, OLD first, `pytest -q -n auto -p no:cacheprovider -m "not vcan and not slow"`
# under /usr/bin/time, and prints per revision: its load average before and after, the wall
# and CPU seconds, the pytest summary line. The ratios are NEW / OLD. Run it on a machine
# as quiet as you can make it; two runs give the spread.
set -euo pipefail

old=${1:?usage: benchmarks/compare_tiers.sh OLD [NEW]}
new=${2:-HEAD}
repo=$(git -C "$(dirname "$0")/.." rev-parse --show-toplevel)
work=$(mktemp -d "${TMPDIR:-/tmp}/compare-tiers.XXXXXX")
echo "compare_tiers: clones in $work"

declare -A wall cpu
for rev in "$old" "$new"; do
    sha=$(git -C "$repo" rev-parse --short "$rev")
    git clone -q "$repo" "$work/$sha"
    git -C "$work/$sha" checkout -q "$sha"
    make -C "$work/$sha" -s .venv/.installed >"$work/install-$sha.log" 2>&1 \
        || { echo "compare_tiers: installing $rev failed (see $work/install-$sha.log)"; exit 1; }
done
for rev in "$old" "$new"; do
    sha=$(git -C "$repo" rev-parse --short "$rev")
    before=$(cut -d' ' -f1-3 /proc/loadavg)
    set +e
    (cd "$work/$sha" && /usr/bin/time -f "%e %U %S" -o "$work/time-$sha" \
        .venv/bin/python -m pytest -q -n auto -p no:cacheprovider -m "not vcan and not slow" \
        >"$work/tier-$sha.log" 2>&1)
    rc=$?
    set -e
    after=$(cut -d' ' -f1-3 /proc/loadavg)
    read -r w u s <"$work/time-$sha"
    wall[$sha]=$w
    cpu[$sha]=$(python3 -c "print(round($u + $s, 1))")
    echo "$rev ($sha): ${wall[$sha]} s wall, ${cpu[$sha]} s CPU, exit $rc, load $before -> $after;" \
        "$(grep -E '^[0-9]+ (passed|failed)|passed|failed' "$work/tier-$sha.log" | tail -1)"
done
o=$(git -C "$repo" rev-parse --short "$old")
n=$(git -C "$repo" rev-parse --short "$new")
python3 -c "print(f'$new / $old: wall {${wall[$n]} / ${wall[$o]}:.2f}, CPU {${cpu[$n]} / ${cpu[$o]}:.2f}')"
