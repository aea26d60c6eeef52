#!/usr/bin/env bash
# Installs every Debian 12 package mocapdb needs to build, test and fuzz.
# Idempotent: packages already present are skipped; safe to run repeatedly.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  clang libclang-rt-14-dev          # libFuzzer target and sanitizer builds
  libeigen3-dev                     # header-only math (rotations, FK)
  libboost-program-options-dev      # CLI
  libsqlite3-dev                    # the library store
  libtorch-dev                      # key-framing model (CPU LibTorch 1.13)
  libopenblas0-pthread              # fast BLAS for LibTorch (else netlib BLAS: ~4x slower)
  libflann-dev liblz4-dev           # nearest-neighbour search (FLANN is header-only; it needs lz4)
  nlohmann-json3-dev                # --json output and JSON sidecars, header-only
  libxxhash-dev                     # content hashes of ingested takes
  libcairo2-dev                     # PNG contact sheets and plots
  libgtest-dev libgmock-dev libbenchmark-dev
  # mocapdb serve: the HTTP server, and the browser its UI test drives
  libcpp-httplib-dev                # HTTP/1.1 server (Debian's compiled build; pkg-config flags)
  chromium                          # headless browser test of the UI (DevTools protocol)
  nodejs                            # runs that test's driver (tests/web/browser_test.mjs)
  # FBX and glTF readers; Blender for the export and add-on tests
  libassimp-dev                     # FBX (binary and ASCII 7.x) through Assimp 5.2
  libtinygltf-dev                   # glTF 2.0 (.gltf, .glb), header-only
  blender                           # headless import/export checks, the add-on test
  python3-numpy                     # Blender's glTF importer imports numpy (not a Depends of blender)
  xvfb                              # a display for the add-on's panel screenshot
  # the shared studio library
  libpq-dev postgresql-15           # PostgreSQL backend; tests start a throwaway cluster
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
