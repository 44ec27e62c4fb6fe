#!/usr/bin/env bash
# usage: benchmarks/experiments/generalist/train.sh VARIANT METHOD SEED [crowdnav-train args]
# A generalist: METHOD trained on the mix of worlds in worlds.json (README.md explains the weights) with
# obstacle nodes on, on the paper's schedule (every other TrainConfig default, as full_schedule/train.sh),
# validated every 500 RL episodes on the mix's fixed validation worlds. VARIANT is generalist or
# unicycle-generalist: the robot setup of rgl_agent.pretrained.VARIANT_ENV goes into --env (the unicycle one
# sets kinematics="unicycle", the original code's rotation constraint).
# Run it inside the environment where crowdnav-rgl is installed (crowdnav-train on PATH), from any folder:
# it works in the repository root of the checkout it belongs to. The run folder is
# $RUNS/METHOD-VARIANT-seedSEED (RUNS defaults to runs/generalist, git-ignored); crowdnav-train's output goes
# to that folder's name + .out / .err. Resumable: re-running a command continues its run folder from last.pt.
# When it has finished, finish.sh VARIANT METHOD SEED tests it on the suite and ships it.
set -euo pipefail
if [ $# -lt 3 ]; then echo "usage: $0 generalist|unicycle-generalist METHOD SEED [crowdnav-train args]" >&2; exit 2; fi
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here/../../.."
v=$1; m=$2; k=$3
env=$(python "$here/variant_env.py" "$v")
runs=${RUNS:-runs/generalist}
run=$runs/$m-$v-seed$k
mkdir -p "$runs"
crowdnav-train --method "$m" --seed "$k" --out "$run" --val-interval 500 --no-progress --obstacle-nodes true \
  --env "$env" --worlds "$(cat "$here/worlds.json")" "${@:4}" >> "$run.out" 2>> "$run.err"
