#!/usr/bin/env bash
# The paper's experiments in one command (Bohg et al., ICRA 2014: Figs. 6, 7, 8, 9 and 11, and
# beyond them the pose correction and the speed): makes the datasets, trains the forests,
# evaluates them and writes one page, index.md with its PNGs, under the run's folder.
#
#   bash benches/paper.sh --quick            # a first look: small sets and forests, minutes
#   bash benches/paper.sh                    # the full run; its page is copied to benches/results/paper/
#   bash benches/paper.sh --out DIR --fresh  # another folder (default out/paper); make everything again
#
# A re-run reuses every dataset, forest and evaluation already made with the same arguments. All
# options: target/release/armpose paper --help.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p armpose
quick=0
out=out/paper
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    case "${args[i]}" in
        --quick) quick=1 ;;
        --out) out=${args[i + 1]:-$out} ;;
        --out=*) out=${args[i]#--out=} ;;
    esac
done
target/release/armpose paper "$@"
if [ "$quick" = 0 ]; then
    mkdir -p benches/results/paper
    rm -f benches/results/paper/*.png benches/results/paper/index.md benches/results/paper/paper.json
    cp "$out"/index.md "$out"/paper.json "$out"/*.png benches/results/paper/
    echo "copied the page to benches/results/paper/"
fi
