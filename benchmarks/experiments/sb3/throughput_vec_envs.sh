#!/usr/bin/env bash
# usage: benchmarks/experiments/sb3/throughput_vec_envs.sh [REPEATS]
# PPO-RGL training throughput (env steps/s over the whole of PPO's learn(), rollouts and updates) on
# 2 SubprocVecEnv workers (the shipped recipe's n_steps 512 per env) against the batched vector env
# with 16 and 64 crowds in one process, at the same 1024 env steps per rollout (n_steps 64 and 16).
# 16,384 env steps per run, progress shaping on, no behaviour cloning; run folders in a temporary
# directory. Run inside the environment where crowdnav-rgl is installed (crowdnav-train on PATH).
set -euo pipefail
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for rep in $(seq "${1:-2}"); do
  for cfg in "subproc 2 512" "batched 16 64" "batched 64 16"; do
    set -- $cfg
    out=$tmp/$1-$2-r$rep
    crowdnav-train --algo ppo --extractor rgl --seed 0 --total-steps 16384 --progress-reward 1.0 --bc-episodes 0 \
      --vec-env "$1" --n-envs "$2" --algo-kwargs "{\"n_steps\": $3}" --checkpoint-every 100000 --out "$out" \
      > "$out.log" 2>&1
    python -c "import json, sys; d = json.load(open(sys.argv[1])); print(sys.argv[2], round(d['steps_per_s']))" \
      "$out/timing.json" "vec_env=$1 n_envs=$2 n_steps=$3:"
  done
done
