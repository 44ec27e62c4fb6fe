#!/usr/bin/env bash
# usage: benchmarks/experiments/full_schedule/finish.sh METHOD SEED [NOTE]
# After a full-schedule run in runs/full/METHOD-seedSEED (train.sh) has finished, into this folder:
# the test set (500 test seeds, best-validation checkpoint) as test/METHOD-seedSEED.json, the learning
# curves as curves/METHOD-seedSEED.png and the run's logs in logs/METHOD-seedSEED/; then ships the
# best checkpoint with its record (NOTE kept in it) into rgl_agent/pretrained.
# Run it inside the environment where crowdnav-rgl is installed, from any folder: it works in the
# repository root of the checkout it belongs to. Every file is written atomically.
set -euo pipefail
if [ $# -lt 2 ]; then echo "usage: $0 METHOD SEED [NOTE]" >&2; exit 2; fi
cd "$(dirname "$0")/../../.."
m=$1; k=$2; name=$m-seed$k; run=runs/full/$name; R=benchmarks/experiments/full_schedule
python -m rgl_agent.training.report evaluate "$run/best.safetensors" --out "$R/test/$name.json"
python -m rgl_agent.training.report plot "$run" --out "$R/curves/$name.png"
python -m rgl_agent.training.report copy-logs "$run" --dest "$R/logs/$name"
python -m rgl_agent.training.report ship "$run" --dest rgl_agent/pretrained --test "$R/test/$name.json" --note "${3:-}"
