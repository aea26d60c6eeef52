#!/usr/bin/env bash
# The README's main job: install deps, build, and run mocapdb end to end on
# the embedded default: a SQLite library file filled from generated takes
# (`mocapdb synth`), or from DATA=path (a .bvh file or a folder of them).
# Training, queries and contact sheets join it as they land (issue 8).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-quickstart-out}"
DB="$OUT/library.db"

bash scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build --target mocapdb
mkdir -p "$OUT"

if [ -n "${DATA:-}" ]; then
  if [ ! -e "$DATA" ]; then
    echo "quickstart: no data at '$DATA'; give DATA=/path/to/takes (a .bvh file or a folder)" >&2
    exit 1
  fi
  SESSION="$(basename "$DATA")"
else
  DATA="$OUT/synth"
  SESSION="synth"
  ./build/mocapdb synth "$DATA" --takes 40 --seed 1
fi

status=0
./build/mocapdb ingest --db "$DB" --session "$SESSION" "$DATA" || status=$?
echo
./build/mocapdb stats --db "$DB" --check
echo
./build/mocapdb sessions --db "$DB"
echo
./build/mocapdb takes --db "$DB" --session "$SESSION" | head -12 || true
./build/mocapdb takes --db "$DB" --json > "$OUT/takes.json"
echo
echo "quickstart: ingested $DATA into $DB (session '$SESSION')"
echo "  the library file:     $DB   (try: build/mocapdb stats --db $DB)"
echo "  all takes as JSON:    $OUT/takes.json"
echo "  the mocapdb binary:   build/mocapdb (try: build/mocapdb --help)"
exit $status
