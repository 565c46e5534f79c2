#!/bin/bash
# Issue 19's headline runs of the best coarser learner (preset tuned, decision interval 8), 10 training seeds,
# 1,000 paired test episodes: `scripts/headline_issue19.sh p0.01|p0|p0.005|p0.02`, then `advdrive claims`.
# The first 5 seeds at p = 0.01 and p = 0 are issue 18's reruns; they resume from their runs folders.
# Rerun to resume.
cd "$(dirname "$0")/.." || exit 1
export SDL_VIDEODRIVER=dummy
mkdir -p logs
base=(--full --preset tuned --group-size 3 --workers ${WORKERS:-2})
case $1 in
  p0.01) args=(--seeds 10 --runs runs/rerun18) ;;
  p0) args=(--seeds 10 --set adversary_lane_change_prob=0 --runs runs/rerun18-p0) ;;
  p0.005|p0.02) args=(--seeds 5 --set adversary_lane_change_prob=${1#p} --runs runs/headline-$1) ;;
  *) echo "usage: $0 p0.01|p0|p0.005|p0.02" >&2; exit 2 ;;
esac
out=results/headline/interval8-$1
t0=$(date +%s)
echo "$(date -Is) start $1: ${base[*]} ${args[*]} --out $out" >> logs/headline.log
.venv/bin/advdrive reproduce "${base[@]}" "${args[@]}" --out $out > "logs/headline-$1.out" 2> "logs/headline-$1.err"
rc=$?
echo "$(date -Is) end $1 rc=$rc wall=$(( $(date +%s) - t0 ))s" >> logs/headline.log
[ $rc = 0 ] && .venv/bin/advdrive claims $out >> "logs/headline-$1.out" 2>> "logs/headline-$1.err"
