#!/usr/bin/env bash
# Makes the Blender add-on's zip: Edit > Preferences > Add-ons > Install...
# (Blender 3.x), or Get Extensions > Install from Disk (4.2+).
# usage: scripts/blender-addon-zip.sh [OUT.zip]
#        (default build/mocapdb_blender.zip)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-build/mocapdb_blender.zip}"
mkdir -p "$(dirname "$out")"
python3 - "$out" <<'PY'
import os, sys, zipfile
out = sys.argv[1]
src = "clients/blender/mocapdb_blender"
with zipfile.ZipFile(out + ".tmp", "w", zipfile.ZIP_DEFLATED) as z:
    for root, dirs, files in os.walk(src):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for f in sorted(files):
            if f.endswith((".pyc", "~")):
                continue
            p = os.path.join(root, f)
            # The folder inside the zip is the add-on's package name.
            z.write(p, os.path.relpath(p, os.path.dirname(src)))
os.replace(out + ".tmp", out)
PY
echo "$out"
