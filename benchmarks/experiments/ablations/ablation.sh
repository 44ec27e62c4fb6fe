#!/bin/bash
# usage: ablation.sh NAME METHOD SEED [crowdnav-train args] -- a paper-schedule run with changed settings
# (validation every 500 RL episodes, as full_schedule.sh) in runs/ablation/NAME-seedSEED. When it ends:
# the test set (500 seeds, best-validation checkpoint), curves and logs go to
# benchmarks/results/ablation/NAME-seedSEED/. Never shipped. Resumable: re-run the same command.
source /work/venv/bin/activate
cd /work/main
name=$1; m=$2; k=$3; run=runs/ablation/$name-seed$k; R=benchmarks/results/ablation/$name-seed$k
mkdir -p runs/ablation $R
crowdnav-train --method $m --seed $k --out $run --val-interval 500 --no-progress "${@:4}" >> $run.out 2>> $run.err || exit 1
python -m rgl_agent.training.report evaluate $run/best.safetensors --out $R/test.json
python -m rgl_agent.training.report plot $run --out $R/curves.png --title "$m seed $k, ablation $name"
cp $run/episodes.csv $run/il.csv $run/val.csv $run/config.json $run/timing.json $R/
echo "$(date -u +%T) finished ablation $name $m seed $k" >> runs/full/stream.log
