#!/bin/bash
# usage: finish_full.sh METHOD SEED [NOTE] -- after a full-schedule run in runs/full/METHOD-seedSEED has
# finished: test-set evaluation (500 test seeds, best-validation checkpoint), curves, logs, shipping
source /work/venv/bin/activate
cd /work/main
m=$1; k=$2; run=runs/full/$m-seed$k; R=benchmarks/results
mkdir -p $R/training_logs/$m-seed$k
python -m rgl_agent.training.report evaluate $run/best.safetensors --out $R/training_test_$m-seed$k.json
python -m rgl_agent.training.report plot $run --out $R/training_curves_$m-seed$k.png
cp $run/episodes.csv $run/il.csv $run/val.csv $run/config.json $run/timing.json $R/training_logs/$m-seed$k/
python -m rgl_agent.training.report ship $run --test $R/training_test_$m-seed$k.json --note "$3"
echo "$(date -u +%T) finished $m seed $k" >> runs/full/stream.log
