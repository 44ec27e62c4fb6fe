#!/usr/bin/env bash
# usage: benchmarks/experiments/generalist/finish.sh VARIANT METHOD SEED [NOTE]
# After a generalist run in $RUNS/METHOD-VARIANT-seedSEED (train.sh) has finished, into $RESULTS (default:
# this folder): its best-validation checkpoint on the generalisation suite (crowdnav-bench --suite
# generalisation, the 500 test seeds of every world, or the first $EPISODES; run into $SUITE, default
# runs/suite/METHOD-VARIANT-seedSEED, with --resume: a killed finish.sh goes on where it stopped) as
# test/METHOD-VARIANT-seedSEED/suite.{md,json,png}, the learning curves as curves/METHOD-VARIANT-seedSEED.png
# and the run's logs in logs/METHOD-VARIANT-seedSEED/; then ships the checkpoint with its record (the suite
# result and NOTE kept in it) into $DEST (default rgl_agent/pretrained) as METHOD-VARIANT-seedSEED.*, which
# rgl_agent.load_pretrained(METHOD, seed=SEED, variant=VARIANT) loads.
# Run it inside the environment where crowdnav-rgl is installed, from any folder: it works in the
# repository root of the checkout it belongs to. Every file is written atomically.
set -euo pipefail
if [ $# -lt 3 ]; then echo "usage: $0 generalist|unicycle-generalist METHOD SEED [NOTE]" >&2; exit 2; fi
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here/../../.."
v=$1; m=$2; k=$3; name=$m-$v-seed$k
python "$here/variant_env.py" "$v" > /dev/null  # refuses a variant that is not a generalist
run=${RUNS:-runs/generalist}/$name; results=${RESULTS:-$here}; dest=${DEST:-rgl_agent/pretrained}
suite=${SUITE:-runs/suite/$name}
crowdnav-bench --suite generalisation --methods "$m" --variants "$v" --checkpoint "$m:$v=$run/best.safetensors" \
  ${EPISODES:+--episodes "$EPISODES"} --resume --no-progress --out "$suite" > /dev/null
mkdir -p "$results/test/$name" "$results/curves"
for f in suite.md suite.json suite.png; do  # not episodes.json (one record per episode, megabytes)
  [ -f "$suite/$f" ] || continue  # suite.png needs matplotlib
  cp "$suite/$f" "$results/test/$name/.$f.$$.tmp" && mv -f "$results/test/$name/.$f.$$.tmp" "$results/test/$name/$f"
done
python -m rgl_agent.training.report plot "$run" --out "$results/curves/$name.png" --title "$m $v seed $k"
python -m rgl_agent.training.report copy-logs "$run" --dest "$results/logs/$name"
python -m rgl_agent.training.report ship "$run" --dest "$dest" --variant "$v" --test "$results/test/$name/suite.json" \
  --note "${4:-}"
