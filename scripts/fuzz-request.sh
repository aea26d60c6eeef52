#!/usr/bin/env bash
# Fuzzes the server's request parsers with libFuzzer (clang, ASan + UBSan).
#   scripts/fuzz-request.sh [SECONDS]     default 600
# The first byte of an input picks the parser (JSON body, URL parameters,
# single values, the JSON shape check); seeds are the abuse cases of
# tests/server/server_abuse_test.cc. The corpus grows in
# build-fuzz/request-corpus; crashes are written to build-fuzz/ as crash-*.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"

cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ -DMOCAPDB_FUZZ=ON \
  -DMOCAPDB_BUILD_BENCHMARKS=OFF > build-fuzz.log 2>&1 || { cat build-fuzz.log; exit 1; }
cmake --build build-fuzz --target request_parse_fuzzer >> build-fuzz.log 2>&1 || { cat build-fuzz.log; exit 1; }

seeds=build-fuzz/request-seeds
mkdir -p build-fuzz/request-corpus "$seeds"
i=0
seed() { printf '%b' "$1" > "$seeds/seed_$i"; i=$((i + 1)); }
seed '\x00{"take": 12, "start_s": 1, "end_s": 5, "k": 10, "space": "both"}'
seed '\x00{"take": "day1/walk", "start_s": 1e400, "k": 1e400}'
seed '\x00{"take": 1, "start_s": -1e300, "end_s": NaN}'
seed '\x00{"bvh": "HIERARCHY\\nROOT a", "name": "\xc3\x28", "mirror": true}'
seed '\x00[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]'
seed '\x01k=10&start_s=0.5&end_s=2&space=latent&mirror=1&session=s&label=a=b'
seed '\x01k=1000000000&start_s=nan&end_s=-1&exclude_take=maybe'
seed '\x02123456789012345678'
seed '\x021e400'
seed '\x03{"a": [1, {"b": "[[[["}]}'
cd build-fuzz
./tests/request_parse_fuzzer -max_total_time="$seconds" -max_len=8192 -timeout=10 \
  -rss_limit_mb=2048 -print_final_stats=1 request-corpus request-seeds 2>&1 | tail -25
