#!/usr/bin/env bash
# Re-runs the comparisons of the APReL paper's claims (README, "Reproducing the paper").
# Usage: bash scripts/paper_comparisons.sh [OUT_DIR] [ENV_ID ...]   (default: runs/, Synthetic + Driver)
set -euo pipefail
usage="Usage: bash scripts/paper_comparisons.sh [OUT_DIR] [ENV_ID ...]"
case ${1:-} in  # --help was taken for OUT_DIR, and compare refused --out --help/pairwise
  -h|--help) echo "$usage   (default: runs/, Synthetic + Driver)"; exit 0 ;;
  -*) echo "paper_comparisons.sh: error: OUT_DIR: expected a folder name, got '$1' ($usage)" >&2
      exit 2 ;;
esac
out=${1:-runs}
shift || true
envs=("$@")
[ ${#envs[@]} -gt 0 ] || envs=(prefgym/Synthetic-v0 prefgym/Driver-v0)
common=(--env "${envs[@]}" --seeds 20 --budget 30 --workers 2 --quiet)

# Strict pairwise vs weak comparisons ("about equal" allowed).
prefgym compare "${common[@]}" --policies mutual_information random --out "$out/pairwise"
prefgym compare "${common[@]}" --policies mutual_information random --query-type weak \
  --out "$out/weak"
# Best-of-K for K = 3, 4 and full rankings of 3.
for k in 3 4; do
  prefgym compare "${common[@]}" --policies mutual_information random --query-size "$k" \
    --out "$out/best-of-$k"
done
prefgym compare "${common[@]}" --policies mutual_information random --query-type ranking \
  --query-size 3 --out "$out/ranking-3"
# Batch methods at b = 5 and 10 against one query at a time.
for b in 5 10; do
  for method in greedy medoids boundary_medoids successive_elimination dpp joint_information; do
    prefgym compare "${common[@]}" --policies mutual_information --batch-size "$b" \
      --batch-method "$method" --out "$out/batch-$b-$method"
  done
done
