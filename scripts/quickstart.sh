#!/usr/bin/env bash
# The README's main job: install deps, build, and run mocapdb end to end on
# the default data (or DATA=path, a BVH file or a folder of them).
# At this stage the end-to-end job is `mocapdb inspect`; ingest, train and
# query join it as they land.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${DATA:-../shared/data/cmu131}"
OUT="${OUT:-quickstart-out}"

bash scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build --target mocapdb

if [ ! -e "$DATA" ]; then
  echo "quickstart: no data at '$DATA'; run with DATA=/path/to/takes (a .bvh file or a folder)" >&2
  exit 1
fi
mkdir -p "$OUT"
mapfile -t files < <(if [ -d "$DATA" ]; then find "$DATA" -iname '*.bvh' | sort; else echo "$DATA"; fi)
if [ ${#files[@]} -eq 0 ]; then
  echo "quickstart: no .bvh files under '$DATA'" >&2
  exit 1
fi
./build/mocapdb inspect "${files[0]}"
status=0
./build/mocapdb inspect --json "${files[@]}" > "$OUT/inspect.json" || status=$?
echo
echo "quickstart: described ${#files[@]} file(s) from $DATA"
echo "  text report of the first file: above"
echo "  JSON reports of all files:     $OUT/inspect.json"
echo "  the mocapdb binary:            build/mocapdb (try: build/mocapdb --help)"
exit $status
