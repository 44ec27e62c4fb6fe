#!/bin/bash
# The paper's full schedule (all TrainConfig defaults: 2000 IL episodes, 50 epochs, 10000 RL episodes,
# epsilon 0.5 -> 0.1 over 4000, target copy every 1000, 100 minibatches of 100 per episode), validation
# every 500 RL episodes instead of 1000 (more candidates for the best-validation checkpoint; it does not
# change training). Resumable: re-running a command continues its run folder from last.pt.
source /work/venv/bin/activate
cd /work/main
m=${1:-mp-rgl-multistep}; k=${2:-0}  # further arguments go to crowdnav-train
crowdnav-train --method $m --seed $k --out runs/full/$m-seed$k --val-interval 500 --no-progress "${@:3}" \
  >> runs/full/$m-seed$k.out 2>> runs/full/$m-seed$k.err
