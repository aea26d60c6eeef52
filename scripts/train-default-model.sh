#!/usr/bin/env bash
# Trains the model shipped as models/default.mkf (embedded in the binary and
# used when a library has no model of its own) on Bandai Namco datasets 1 and
# 2, then evaluates it on the held-out split. Writes MODEL (default
# models/default.mkf), MODEL.report.json (training) and MODEL.eval.txt.
#
#   bash scripts/train-default-model.sh [MODEL] [SEED]
#
# EPOCHS (default 150; 72 with CODE_USAGE_WEIGHT=0 gives the 72-epoch model
# of docs/model.md's table, 24 with CODEBOOK_EMA=0 CODE_USAGE_WEIGHT=0 the
# 12-minute one),
# VARIANT (vq; ae or cnn-vq to measure the other encoders on the same recipe),
# CODE_USAGE_WEIGHT (train's --code-usage-weight; 0.1, as the shipped model
# was trained; 0 gave the model shipped before it), CODEBOOK_EMA (train's
# --codebook-ema; 0.99, as the shipped model was trained; 0 for codes moved
# by gradient, as the models shipped before 2026-12-21) and RARE_CODE_SHARE
# (train's --rare-code-share; 0, measured in docs/model.md) and MIRROR (train's
# --mirror, the share of windows mirrored left/right; 0.5 by default) may be
# set in the environment.
#
# Needs a Release build in build/ (see README). About 87 min on 2 cores (2026-12-21).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-models/default.mkf}"
seed="${2:-1}"
epochs="${EPOCHS:-150}"
variant="${VARIANT:-vq}"
code_usage="${CODE_USAGE_WEIGHT:-0.1}"
codebook_ema="${CODEBOOK_EMA:-0.99}"
rare_code_share="${RARE_CODE_SHARE:-0}"
mirror="${MIRROR:-0.5}"
bandai2="$(bash scripts/unpack-bandai2.sh)/data"
bandai1="${MOCAPDB_DATA_DIR:-$(pwd)/../shared/data}/bandai1/data"
mkdir -p "$(dirname "$out")"
./build/mocapdb train --data "$bandai2" "$bandai1" --out "$out" \
  --variant "$variant" --epochs "$epochs" --stride 0.2 --seed "$seed" \
  --code-usage-weight "$code_usage" --codebook-ema "$codebook_ema" \
  --rare-code-share "$rare_code_share" --mirror "$mirror" --json \
  > "${out%.mkf}.report.json"
./build/mocapdb eval --model "$out" --data "$bandai2" "$bandai1" \
  --max-windows 2000 --quiet > "${out%.mkf}.eval.txt"
rm -f "$out.ckpt" "$out.ckpt.best" "$out.ckpt.optim"
cat "${out%.mkf}.eval.txt"
