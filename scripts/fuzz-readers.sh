#!/usr/bin/env bash
# Fuzzes the FBX and glTF readers in-process with libFuzzer (clang, ASan +
# UBSan), beside scripts/fuzz-bvh.sh.
#   scripts/fuzz-readers.sh [SECONDS] [fbx|gltf|both]   default 600, both
# Seeds: the shared interchange files, each also truncated at half, with
# bytes flipped, and (glTF) with an accessor count of 2^31; corpora grow in
# build-fuzz/corpus-<reader>. Crashes are written to build-fuzz/ as crash-*.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
which="${2:-both}"
data="${MOCAPDB_DATA_DIR:-$(pwd)/../shared/data}/interchange"

cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ -DMOCAPDB_FUZZ=ON \
  -DMOCAPDB_BUILD_BENCHMARKS=OFF > build-fuzz.log 2>&1 || { cat build-fuzz.log; exit 1; }
cmake --build build-fuzz --target fbx_reader_fuzzer gltf_reader_fuzzer \
  >> build-fuzz.log 2>&1 || { cat build-fuzz.log; exit 1; }

seed() {  # seed DIR FILE...: each file, truncated, and bit-flipped
  local dir=$1; shift
  mkdir -p "$dir"
  python3 - "$dir" "$@" <<'PY'
import os, random, sys, re
out, files = sys.argv[1], sys.argv[2:]
rng = random.Random(30)
for i, f in enumerate(files):
    b = open(f, 'rb').read()
    open(f'{out}/s{i}', 'wb').write(b)
    open(f'{out}/s{i}_half', 'wb').write(b[:len(b) // 2])
    flipped = bytearray(b)
    for _ in range(16):
        k = rng.randrange(len(flipped)); flipped[k] ^= 1 << rng.randrange(8)
    open(f'{out}/s{i}_flip', 'wb').write(bytes(flipped))
    huge = re.sub(rb'"count":\s*\d+', b'"count":2147483648', b, count=3)
    if huge != b: open(f'{out}/s{i}_huge', 'wb').write(huge)
PY
}
cd build-fuzz
run() {  # run READER LEAKS SEEDS...
  local reader=$1 leaks=$2; shift 2
  seed "seeds-$reader" "$@"
  mkdir -p "corpus-$reader"
  ASAN_OPTIONS="detect_leaks=$leaks" ./tests/${reader}_reader_fuzzer -max_total_time="$seconds" -max_len=1048576 \
    -timeout=20 -rss_limit_mb=4096 -print_final_stats=1 -detect_leaks="$leaks" \
    "corpus-$reader" "seeds-$reader" 2>&1 | tail -15
}
if [ "$which" != gltf ]; then
  # Assimp 5.2 leaks on its FBX error paths (not ours to fix; the reader
  # child exits after each file): leak detection off for this target only.
  run fbx 0 "$data"/open/*_7*.fbx "$data"/open/*_6100_*.fbx
fi
if [ "$which" != fbx ]; then
  run gltf 1 "$data"/open/Fox.glb "$data"/open/RobotExpressive.glb
fi
