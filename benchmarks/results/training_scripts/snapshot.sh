#!/bin/bash
# usage: snapshot.sh RUN_DIR [TITLE] -- copy a training run that is still in progress (its config, logs,
# timing and curves; not last.pt) into benchmarks/results/in_progress/<run name>/ and commit that folder
# only. Used when a session ends before a run does; the run folder stays resumable.
source /work/venv/bin/activate
cd /work/main
r=${1%/}; name=$(basename $r); D=benchmarks/results/in_progress/$name
[ -f $r/config.json ] || { echo "snapshot.sh: $r is not a run folder (no config.json)" >&2; exit 1; }
mkdir -p $D && cp $r/config.json $r/il.csv $r/val.csv $r/timing.json $r/episodes.csv $D/ 2>/dev/null
python -m rgl_agent.training.report plot $r --out $D/curves.png --title "${2:-$name}, IN PROGRESS" > /dev/null 2>&1
n=$(tail -n1 $r/episodes.csv | cut -d, -f1,2)
git add $D && git commit -qm "in-progress $name: logs and curves at ${n/,/ episode } (checkpoint in $r, resumable)" -- $D
