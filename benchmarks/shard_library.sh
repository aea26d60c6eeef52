#!/usr/bin/env bash
# Builds the shard benchmark's library: batches of `mocapdb synth` takes,
# each batch a new seed (distinct procedural motion, never a copy) on a
# rotating skeleton convention, ingested with the shipped model, until the
# library holds TARGET windows (or STOP_AT, a `date +%s` time, passes).
# The BVH of a batch is deleted once it is in the library.
#   benchmarks/shard_library.sh MOCAPDB LIB WORKDIR [TARGET] [STOP_AT]
set -euo pipefail
bin=$1 lib=$2 work=$3 target=${4:-4000000} stop_at=${5:-0}
conventions=(default bandai cmu lafan1 mixamo smpl unreal humanik xsens
  optitrack rokoko max pfnn)
mkdir -p "$work"
windows() {
  [ -f "$lib" ] || { echo 0; return; }
  "$bin" stats --db "$lib" --json |
    python3 -c 'import json,sys; print(sum(m["windows"] for m in json.load(sys.stdin)["per_model"]))'
}
seed=1
while :; do
  n=$(windows)
  echo "$(date -u +%T) windows $n"
  [ "$n" -ge "$target" ] && break
  [ "$stop_at" -gt 0 ] && [ "$(date +%s)" -ge "$stop_at" ] && break
  conv=${conventions[$(((seed - 1) % ${#conventions[@]}))]}
  dir=$work/batch$seed
  if ! "$bin" sessions --db "$lib" --json 2>/dev/null | grep -q "\"synth$seed\""; then
    rm -rf "$dir"
    nice -n 10 "$bin" synth "$dir" --takes 400 --seed "$seed" \
      --min-seconds 20 --max-seconds 60 --skeleton "$conv" >/dev/null
    nice -n 10 "$bin" ingest --db "$lib" --session "synth$seed" --quiet \
      "$dir" | head -1
    rm -rf "$dir"
  fi
  seed=$((seed + 1))
done
