#!/usr/bin/env bash
# Unpacks Bandai Namco dataset 2 (../shared/data/bandai2/bandai2-train.tar.xz)
# once, outside version control: into build/data/ by default, or DEST.
# Idempotent: an unpacked copy with all 2,552 takes is left as it is.
#
#   bash scripts/unpack-bandai2.sh [DEST]    # prints the data folder
set -euo pipefail
cd "$(dirname "$0")/.."
data="${MOCAPDB_DATA_DIR:-$(pwd)/../shared/data}"
archive="$data/bandai2/bandai2-train.tar.xz"
dest="${1:-build/data}"
if [ ! -f "$archive" ]; then
  echo "unpack-bandai2: $archive not found (set MOCAPDB_DATA_DIR)" >&2
  exit 1
fi
mkdir -p "$dest"
takes=$(find "$dest/bandai2/data" -name '*.bvh' 2>/dev/null | wc -l || true)
if [ "$takes" -ne 2552 ]; then
  echo "unpack-bandai2: unpacking $archive into $dest" >&2
  rm -rf "$dest/bandai2.partial"
  mkdir -p "$dest/bandai2.partial"
  tar -xJf "$archive" -C "$dest/bandai2.partial"
  rm -rf "$dest/bandai2"
  mv "$dest/bandai2.partial/bandai2" "$dest/bandai2"
  rmdir "$dest/bandai2.partial"
  takes=$(find "$dest/bandai2/data" -name '*.bvh' | wc -l)
  if [ "$takes" -ne 2552 ]; then
    echo "unpack-bandai2: expected 2552 takes, found $takes" >&2
    exit 1
  fi
fi
echo "$(cd "$dest/bandai2" && pwd)"
