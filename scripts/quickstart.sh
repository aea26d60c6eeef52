#!/usr/bin/env bash
# The README's main job, from a fresh Debian 12 machine (as root): install the
# dependencies, build, then run scripts/quickstart-run.sh: a library file
# filled from generated takes (`mocapdb synth`) or from DATA=path, encoded
# and indexed with the shipped default model, two example queries, a take's
# contact sheet and page, and where everything is.
#   bash scripts/quickstart.sh
#   DATA=/path/to/session bash scripts/quickstart.sh
# Knobs (environment): OUT (quickstart-out), DATA, TAKES (40 synth takes),
# TRAIN_MINUTES or TRAIN_EPOCHS (train the library's own model too), SEED.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build --target mocapdb
BIN=build/mocapdb exec bash scripts/quickstart-run.sh
