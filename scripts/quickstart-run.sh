#!/usr/bin/env bash
# The quickstart flow on an already built mocapdb (BIN): synth or DATA ->
# ingest (encoded at once with the shipped default model) -> two queries ->
# browse a take (contact sheet, HTML page, key-frame export) -> where
# everything is. With TRAIN_MINUTES or TRAIN_EPOCHS it also trains the
# library's own model (seed SEED), makes it active and re-encodes. The
# quickstart test runs it at a small size.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN="${BIN:-build/mocapdb}"
OUT="${OUT:-quickstart-out}"
TAKES="${TAKES:-40}"
TRAIN_MINUTES="${TRAIN_MINUTES:-}"
TRAIN_EPOCHS="${TRAIN_EPOCHS:-}"
SEED="${SEED:-1}"
DB="$OUT/library.db"
step() { echo; echo "== $*"; }

mkdir -p "$OUT"
if [ -n "${DATA:-}" ]; then
  if [ ! -e "$DATA" ]; then
    echo "quickstart: no data at '$DATA'; give DATA=/path/to/takes (a .bvh file or a folder)" >&2
    exit 1
  fi
  SESSION="$(basename "$DATA")"
  SESSION="${SESSION%.*}"
else
  DATA="$OUT/synth"
  SESSION="synth"
  step "generate $TAKES labelled takes"
  "$BIN" synth "$DATA" --takes "$TAKES" --seed 1
fi

status=0
step "ingest $DATA into $DB (session '$SESSION')"
"$BIN" ingest --db "$DB" --session "$SESSION" "$DATA" || status=$?
"$BIN" stats --db "$DB" --check

if [ -n "$TRAIN_MINUTES$TRAIN_EPOCHS" ]; then
  step "train the library's own model (seed $SEED) and make it active"
  if [ -n "$TRAIN_EPOCHS" ]; then budget=(--epochs "$TRAIN_EPOCHS"); else budget=(--max-minutes "$TRAIN_MINUTES"); fi
  "$BIN" train --db "$DB" --activate --name quickstart --seed "$SEED" "${budget[@]}"
  step "encode every take with it and build the search index"
  "$BIN" reindex --db "$DB"
fi
"$BIN" models --db "$DB"

# The longest file is the example: a take long enough for the queries.
CLIP="$(find "$DATA" -type f -iname '*.bvh' -printf '%s\t%p\n' | sort -rn | head -1 | cut -f2)"
if [ -z "$CLIP" ]; then echo "quickstart: no .bvh files under $DATA" >&2; exit 1; fi
TAKE="$SESSION/$(basename "${CLIP%.*}")"

step "query 1: seconds 1-5 of take $TAKE, other takes only"
"$BIN" query --db "$DB" --take "$TAKE" --start 1 --end 5 --exclude-take -k 5
"$BIN" query --db "$DB" --take "$TAKE" --start 1 --end 5 --exclude-take -k 5 --json > "$OUT/query1.json"

step "query 2: the file $CLIP as an example clip, mirrored, hits exported as BVH"
"$BIN" query --db "$DB" "$CLIP" --end 90f --mirror -k 5 --space both --export "$OUT/hits"
"$BIN" query --db "$DB" "$CLIP" --end 90f --mirror -k 5 --space both --json > "$OUT/query2.json"

step "browse the take's key-frames"
"$BIN" browse --db "$DB" --take "$TAKE" --png "$OUT/contact-sheet.png" \
  --html "$OUT/take.html" --keyframes-bvh "$OUT/keyframes/take.bvh" \
  --reconstruction-bvh "$OUT/reconstruction.bvh" | tail -n 12
"$BIN" browse --db "$DB" --json > "$OUT/library.json"

echo
echo "quickstart: done. Where everything is:"
echo "  the library file:        $DB   (build/mocapdb stats --db $DB)"
echo "  its search index:        $DB.index/"
if [ -n "$TRAIN_MINUTES$TRAIN_EPOCHS" ]; then
echo "  the trained model:       $DB.train.mkf (registered and active in the library)"
else
echo "  the model:               the shipped default model, registered and active"
echo "                           (train your own: $BIN train --db $DB --activate)"
fi
echo "  query results (JSON):    $OUT/query1.json, $OUT/query2.json; hit BVHs in $OUT/hits/"
echo "  contact sheet:           $OUT/contact-sheet.png"
echo "  offline page:            $OUT/take.html"
echo "  key poses + times:       $OUT/keyframes/take.bvh, $OUT/keyframes/take.keyframes.json"
echo "  reconstruction:          $OUT/reconstruction.bvh"
echo "  sessions and takes:      $OUT/library.json"
echo "  the mocapdb binary:      $BIN (try: $BIN --help)"
exit $status
