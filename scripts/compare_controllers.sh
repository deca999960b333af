#!/usr/bin/env bash
# Every shipped controller on the test and the stress reference, each a `finger run` over DDS,
# recorded to bags/compare/ and judged from its bag; prints one table row per run (about 5 minutes
# on a 2-core machine). The table of docs/controllers.md comes from this script.
set -euo pipefail
cd "$(dirname "$0")/.."
finger=.venv/bin/finger
weights=src/fmc_controller/weights
policies=src/rl_controller/policies
for trajectory in test stress; do
  for entry in oracle: pi: fmc: "fmc:$weights/fmc_sac.yaml" "fmc:$weights/fmc_dqn.yaml" "fmc:$weights/fmc_direct.yaml" \
               lstm_open: lstm_closed: \
               "rl:$policies/ddpg" "rl:$policies/dqn" "rl:$policies/sac"; do
    controller=${entry%%:*}
    file=${entry#*:}
    name="${controller}_$(basename "${file:-default}" .yaml)_${trajectory}"
    args=(run --controller "$controller" --trajectory "$trajectory" --name "$name" --bags bags/compare
          --out "results/compare/$name")
    [ -n "$file" ] && args+=(--controller-file "$file")
    "$finger" "${args[@]}" 2>/dev/null | grep "^| $name"
  done
done
