#!/bin/bash
# usage: stream.sh END_HHMM method1 method2 ; each method gets half of the remaining time (second: the rest)
source /work/venv/bin/activate
cd /work/main
END=$1; shift
SCHED="--seed 0 --il-episodes 2000 --il-epochs 50 --rl-episodes 3000 --epsilon-decay-episodes 1200 --target-update-interval 100 --val-interval 250 --checkpoint-interval 50 --num-envs 4 --no-progress"
n=$#
for m in "$@"; do
  now=$(date -u +%s); end=$(date -u -d "today $END" +%s)
  left=$(( (end - now) / 60 ))
  cap=$(( left / n ))
  echo "$(date -u +%T) start $m cap ${cap} min" >> runs/stream.log
  crowdnav-train --method $m --out runs/$m-seed0 $SCHED --stop-after-minutes $cap > runs/$m-seed0.out 2> runs/$m-seed0.err
  echo "$(date -u +%T) end $m rc $?" >> runs/stream.log
  n=$((n - 1))
done
