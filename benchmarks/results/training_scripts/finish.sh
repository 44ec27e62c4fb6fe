#!/bin/bash
# usage: finish.sh METHOD  -- test-set evaluation, curves, logs, ship into rgl_agent/pretrained
source /work/venv/bin/activate
cd /work/main
m=$1; k=${3:-0}; run=runs/$m-seed$k; R=benchmarks/results
mkdir -p $R/training_logs/$m-seed$k
python -m rgl_agent.training.report evaluate $run/best.safetensors --out $R/training_test_$m-seed$k.json
python -m rgl_agent.training.report plot $run --out $R/training_curves_$m-seed$k.png
cp $run/episodes.csv $run/il.csv $run/val.csv $run/config.json $run/timing.json $R/training_logs/$m-seed$k/
python -m rgl_agent.training.report ship $run --test $R/training_test_$m-seed$k.json --note "$2"
echo "$(date -u +%T) finished $m" >> runs/stream.log
