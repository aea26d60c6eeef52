#!/usr/bin/env bash
# Installs three.js (the version pinned in tests/three/package-lock.json)
# into tests/three/node_modules for the GLTFLoader check of .glb exports
# (tests/three/check_glb_import.mjs, run by gltf_import_tests). Idempotent:
# nothing is fetched when the pinned version is there. Needs npm.
set -euo pipefail
cd "$(dirname "$0")/../tests/three"
want=$(node -e 'console.log(require("./package-lock.json").packages["node_modules/three"].version)')
have=$(node -e 'try { console.log(require("./node_modules/three/package.json").version) } catch (e) { console.log("") }')
if [ "$have" = "$want" ]; then
  echo "install-three: three $have present"
  exit 0
fi
echo "install-three: installing three $want (npm ci, from the lock file)"
npm ci --no-audit --no-fund --loglevel=error
