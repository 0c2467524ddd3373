#!/bin/bash
# Issue 49, the stop-sign hypothesis (results/analysis/stop_hold.py reads the two runs): one round from il-s0 on val, both arms in one process (the same
# collection order), differing only in takeover.stop_hold. Compare round-01/eval-val.json paired by route.
cd "$(dirname "$0")/../.." && . .venv/bin/activate
set -e
RULES="--set takeover.red_light_trigger=true --set takeover.stop_sign_trigger=true --set takeover.speeding_trigger=true --set takeover.off_route_trigger=true --set takeover.emergency_trigger=true"
for arm in off on; do
  hold=$([ $arm = on ] && echo true || echo false)
  takead run --local --init results/work/il-s0 --demos results/work/demos --preset takead $RULES \
      --set learner.seed=0 --set run.test_chosen=false --set takeover.stop_hold=$hold --rounds 1 \
      --out results/work/screen-stop-hold-$arm-s0 --auto-resume --quiet > results/work/screen-stop-hold-$arm.log 2>&1
done
echo done > results/work/screen-stop-hold.done
