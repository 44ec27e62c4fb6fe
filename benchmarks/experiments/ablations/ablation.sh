#!/usr/bin/env bash
# usage: benchmarks/experiments/ablations/ablation.sh NAME METHOD SEED [crowdnav-train args]
# A paper-schedule run with changed settings (validation every 500 RL episodes, as
# full_schedule/train.sh) in runs/ablation/NAME-seedSEED (git-ignored; crowdnav-train's output in
# runs/ablation/NAME-seedSEED.out / .err). When it ends: the test set (500 seeds, best-validation
# checkpoint) as test.json, the curves as curves.png and the run's logs go to NAME-seedSEED/ in this
# folder. Never shipped. Resumable: re-run the same command.
# Run it inside the environment where crowdnav-rgl is installed, from any folder: it works in the
# repository root of the checkout it belongs to. Every file is written atomically.
set -euo pipefail
if [ $# -lt 3 ]; then echo "usage: $0 NAME METHOD SEED [crowdnav-train args]" >&2; exit 2; fi
cd "$(dirname "$0")/../../.."
name=$1; m=$2; k=$3; run=runs/ablation/$name-seed$k; R=benchmarks/experiments/ablations/$name-seed$k
mkdir -p runs/ablation "$R"
crowdnav-train --method "$m" --seed "$k" --out "$run" --val-interval 500 --no-progress "${@:4}" \
  >> "$run.out" 2>> "$run.err"
python -m rgl_agent.training.report evaluate "$run/best.safetensors" --out "$R/test.json"
python -m rgl_agent.training.report plot "$run" --out "$R/curves.png" --title "$m seed $k, ablation $name"
for f in episodes.csv il.csv val.csv config.json timing.json; do
  cp "$run/$f" "$R/.$f.$$.tmp" && mv -f "$R/.$f.$$.tmp" "$R/$f"
done
