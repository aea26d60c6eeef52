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
# Debian's Assimp 5.2 is built with ai_assert on: some malformed FBX files
# abort inside it (FBXConverter's asserts; the binary tokenizer's are
# pre-empted by fbx_reader.cc's record check), or make it allocate past the
# limit. mocapdb parses FBX in a reader child under time and memory limits,
# so such a file fails alone (Isolation tests). The FBX run keeps fuzzing
# past them, then checks every input it kept: a crash whose first frame
# outside the runtime is not in libassimp fails the run, and `mocapdb
# inspect` (the product's path, through the child) must report each input
# as a failed file (exit 1) within a minute, never crash or hang.
run_fbx() {  # run_fbx SEEDS...
  local product="${MOCAPDB_BIN:-$(pwd)/../build/mocapdb}"
  [ -x "$product" ] || { echo "fuzz-readers: $product is not built (the" \
    "release build's, or set MOCAPDB_BIN)"; exit 1; }
  seed seeds-fbx "$@"
  mkdir -p corpus-fbx artifacts-fbx
  rm -f artifacts-fbx/*
  ASAN_OPTIONS=detect_leaks=0 ./tests/fbx_reader_fuzzer -fork=1 \
    -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 \
    -max_total_time="$seconds" -max_len=1048576 -timeout=20 \
    -rss_limit_mb=4096 -detect_leaks=0 -artifact_prefix=artifacts-fbx/ \
    corpus-fbx seeds-fbx > fuzz-fbx.log 2>&1 || true
  # Fork mode exits with the last ignored input's code (70, 71, 77): the
  # run's own end is its "fuzzed for" line.
  grep -q "INFO: fuzzed for" fuzz-fbx.log || { tail -30 fuzz-fbx.log; exit 1; }
  grep -E "^#[0-9]+: cov" fuzz-fbx.log | tail -1
  local ours=0 assimp=0 other=0 bad=0
  for c in artifacts-fbx/*; do
    [ -e "$c" ] || continue
    cp "$c" product-check.fbx
    timeout 60 "$product" inspect product-check.fbx > /dev/null 2>&1 && rc=0 || rc=$?
    if [ "$rc" -ne 1 ]; then
      bad=$((bad + 1))
      echo "mocapdb inspect exited $rc (not 1, a reported failure) on $c"
    fi
    case "$(basename "$c")" in
      crash-*)
        # Replaying a crash exits with libFuzzer's error code (77): under
        # pipefail that must not end the script, so keep the trace first.
        ASAN_OPTIONS=detect_leaks=0 ./tests/fbx_reader_fuzzer "$c" > replay.log 2>&1 || true
        frame=$(grep -E '^ +#[0-9]+ ' replay.log |
          grep -vE 'libc\.so|fuzzer::|__sanitizer|LLVMFuzzer|in (abort|raise|__pthread_kill)' |
          head -1 || true)
        if [[ "$frame" == *libassimp.so* ]]; then
          assimp=$((assimp + 1))
        else
          ours=$((ours + 1))
          echo "crash outside Assimp: $c"
          tail -40 replay.log
        fi ;;
      *) other=$((other + 1)) ;;
    esac
  done
  echo "fbx: $assimp crash input(s) inside Assimp, $other out of memory or time" \
    "(each a failed file through the reader child), $ours crash(es) elsewhere," \
    "$bad not reported as a failed file"
  [ "$ours" -eq 0 ] && [ "$bad" -eq 0 ]
}
if [ "$which" != gltf ]; then
  # Assimp 5.2 leaks on its FBX error paths (not ours to fix; the reader
  # child exits after each file): leak detection off for this target only.
  run_fbx "$data"/open/*_7*.fbx "$data"/open/*_6100_*.fbx
fi
if [ "$which" != fbx ]; then
  run gltf 1 "$data"/open/Fox.glb "$data"/open/RobotExpressive.glb
fi
