#!/usr/bin/env bash
# usage: benchmarks/experiments/full_schedule/train.sh [METHOD] [SEED] [crowdnav-train args]
# The paper's full schedule (all TrainConfig defaults: 2000 IL episodes, 50 epochs, 10000 RL episodes,
# epsilon 0.5 -> 0.1 over 4000, target copy every 1000, 100 minibatches of 100 per episode), validation
# every 500 RL episodes instead of 1000 (more candidates for the best-validation checkpoint; it does not
# change training). METHOD defaults to mp-rgl-multistep, SEED to 0.
# Run it inside the environment where crowdnav-rgl is installed (crowdnav-train on PATH), from any folder:
# it works in the repository root of the checkout it belongs to. The run folder is runs/full/METHOD-seedSEED
# (git-ignored), crowdnav-train's output goes to runs/full/METHOD-seedSEED.out / .err. Resumable: re-running
# a command continues its run folder from last.pt. When it has finished, finish.sh METHOD SEED writes the
# test result, curves and logs into this folder.
set -euo pipefail
cd "$(dirname "$0")/../../.."
m=${1:-mp-rgl-multistep}; k=${2:-0}
run=runs/full/$m-seed$k
mkdir -p runs/full
crowdnav-train --method "$m" --seed "$k" --out "$run" --val-interval 500 --no-progress "${@:3}" \
  >> "$run.out" 2>> "$run.err"
