#!/usr/bin/env bash
# Fuzzes the BVH reader with libFuzzer (clang, ASan + UBSan).
#   scripts/fuzz-bvh.sh [SECONDS]     default 600
# The corpus starts from the shared BVH files (headers plus a few frames, so
# mutations reach both the hierarchy and the MOTION parser) and grows in
# build-fuzz/corpus. Crashes are written to build-fuzz/ as crash-*.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
data="${MOCAPDB_DATA_DIR:-$(pwd)/../shared/data}"

cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ -DMOCAPDB_FUZZ=ON \
  -DMOCAPDB_BUILD_BENCHMARKS=OFF > build-fuzz.log 2>&1 || { cat build-fuzz.log; exit 1; }
cmake --build build-fuzz --target bvh_reader_fuzzer >> build-fuzz.log 2>&1 || { cat build-fuzz.log; exit 1; }

mkdir -p build-fuzz/corpus build-fuzz/seeds
if [ -d "$data" ]; then
  i=0
  for f in "$data"/cmu131/*.bvh "$data"/bandai1/data/*_00[1].bvh; do
    [ -f "$f" ] || continue
    # Header and the first 3 frames keep seeds small.
    header_end=$(grep -n '^Frame Time' "$f" | head -1 | cut -d: -f1)
    head -n $((header_end + 3)) "$f" | sed "s/^Frames:.*/Frames: 3/" > "build-fuzz/seeds/seed_$i.bvh"
    i=$((i + 1))
    [ $i -ge 20 ] && break
  done
fi
cd build-fuzz
./tests/bvh_reader_fuzzer -max_total_time="$seconds" -max_len=65536 -timeout=10 \
  -rss_limit_mb=4096 -print_final_stats=1 corpus seeds 2>&1 | tail -25
