#!/usr/bin/env bash
# Median optimisation step of two icd-slam builds in alternating pairs on one machine
# (BENCHMARKS.md, icd-slam, issue 23). Usage:
#   alternating_speed.sh BEFORE_BIN BEFORE_DATA AFTER_BIN AFTER_DATA WEIGHTS [PAIRS]
# Prints "<build> <sequence> <pair> optimize_ms_median marginalize_ms_median wall_s".
set -euo pipefail
before_bin=$1 before_data=$2 after_bin=$3 after_data=$4 weights=$5 pairs=${6:-5}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for k in $(seq 1 "$pairs"); do
  for v in before after; do
    if [ "$v" = before ]; then bin=$before_bin data=$before_data; else bin=$after_bin data=$after_data; fi
    for s in indoor_forward_9 indoor_forward_3; do
      "$bin" --data "$data" --sequence "$s" --mode icd --weights "$weights" --deterministic \
        --out "$out/$v-$s-$k.tum" > /dev/null
      python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], d['optimize_ms_median'], d['marginalize_ms_median'], d['wall_s'])" \
        "$out/$v-$s-$k.json" "$v $s $k"
    done
  done
done
