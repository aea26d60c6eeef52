#!/usr/bin/env bash
# The Blender add-on's test: a small library (bandai1 subset + cmu131 with
# the shipped model), `mocapdb serve` with a token, then headless Blender
# runs tests/blender/addon_test.py (against serve, then against a front over
# two shards) and installs the zip.
# Then Blender's UI under Xvfb runs tests/blender/panel_ui.py: the modal
# path (worker thread, timer) and the panel's screenshot.
# usage: tests/blender/run_addon_test.sh MOCAPDB_BINARY [SHARED_DATA_DIR [PNG]]
# ($MOCAPDB_DATA_DIR wins, as in the other tests). The README's screenshot:
#   tests/blender/run_addon_test.sh build/mocapdb ../shared/data \
#     docs/img/blender-panel.png
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
mocapdb="$(realpath "$1")"
data="${MOCAPDB_DATA_DIR:-${2:-$repo/../shared/data}}"
shot="${3:-}"
if ! command -v blender >/dev/null || ! command -v xvfb-run >/dev/null; then
  echo "FAIL: blender or xvfb-run is not installed; install them with" >&2
  echo "  sudo apt-get install blender xvfb   (or: bash scripts/install-deps.sh)" >&2
  exit 1
fi
for d in "$data/bandai1/data" "$data/cmu131" "$data/interchange/open"; do
  [ -d "$d" ] || { echo "FAIL: shared data missing: $d" >&2; exit 1; }
done

work="$(mktemp -d)"
pids=()
cleanup() {
  for pid in "${pids[@]}"; do
    kill "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  rm -rf "$work"
}
trap cleanup EXIT

# start NAME PATTERN mocapdb-args...: runs mocapdb in the background, waits
# for PATTERN in its log and sets $url to the address it listens on.
start() {
  local name=$1 pattern=$2; shift 2
  "$mocapdb" "$@" >"$work/$name.log" 2>&1 &
  local pid=$!
  pids+=("$pid")
  url=""
  for _ in $(seq 1 600); do
    if grep -q "$pattern" "$work/$name.log"; then
      url="$(grep -o 'http://127.0.0.1:[0-9]*' "$work/$name.log" | head -1)"
      break
    fi
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.1
  done
  if [ -z "$url" ]; then
    echo "FAIL: mocapdb $name did not get ready:" >&2; cat "$work/$name.log" >&2
    exit 1
  fi
}

# 15 Bandai takes (every 12th file: all contents) and the three CMU takes.
mapfile -t bandai < <(ls "$data"/bandai1/data/*.bvh | awk 'NR % 12 == 1')
"$mocapdb" ingest --db "$work/lib.db" --session bandai -q "${bandai[@]}"
"$mocapdb" ingest --db "$work/lib.db" --session cmu -q "$data"/cmu131/*.bvh

token="addon-test-$$"
start serve "ready:" serve --db "$work/lib.db" --port 0 --token "$token"
echo "server at $url"

export BLENDER_USER_CONFIG="$work/config" BLENDER_USER_SCRIPTS="$work/scripts"
blender -b --factory-startup --python-exit-code 1 \
  --python "$repo/tests/blender/addon_test.py" -- \
  --addon-dir "$repo/clients/blender" --server "$url" --token "$token" \
  --bvh "$data/cmu131/131_01.bvh" --session bandai \
  --glb "$data/interchange/open/CesiumMan.glb"

# The same through a studio's one address: a front over two shards of the
# library (find, apply onto the rig, import, open in the browser).
start shard0 "ready:" serve --db "$work/lib.db" --port 0 --token "$token" \
  --shard 0/2
shard0="$url"
start shard1 "ready:" serve --db "$work/lib.db" --port 0 --token "$token" \
  --shard 1/2
shard1="$url"
start front "listening" front --port 0 --token "$token" \
  --shard-token "$token" --shards "$shard0,$shard1"
front="$url"
echo "front at $front over $shard0 and $shard1"
blender -b --factory-startup --python-exit-code 1 \
  --python "$repo/tests/blender/addon_test.py" -- \
  --addon-dir "$repo/clients/blender" --server "$front" --token "$token" \
  --bvh "$data/cmu131/131_01.bvh" --session bandai
url="$(grep -o 'http://127.0.0.1:[0-9]*' "$work/serve.log" | head -1)"

bash "$repo/scripts/blender-addon-zip.sh" "$work/mocapdb_blender.zip"
blender -b --factory-startup --python-exit-code 1 \
  --python "$repo/tests/blender/zip_install_test.py" -- \
  "$work/mocapdb_blender.zip"
# The UI: a blend file opens without the splash screen.
blender -b --factory-startup --python-expr \
  "import bpy; bpy.ops.wm.save_as_mainfile(filepath='$work/empty.blend')" \
  >/dev/null
xvfb-run -a -s '-screen 0 1280x800x24' \
  blender --factory-startup --enable-event-simulate \
  --window-geometry 0 0 1100 720 "$work/empty.blend" \
  --python "$repo/tests/blender/panel_ui.py" -- \
  --addon-dir "$repo/clients/blender" --server "$url" --token "$token" \
  --bvh "$data/cmu131/131_01.bvh" --session bandai --widen 170 \
  --out "${shot:-$work/panel.png}"
echo "PASS"
