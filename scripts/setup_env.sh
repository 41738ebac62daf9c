#!/usr/bin/env bash
# Creates .venv with the pinned stack (requirements*.txt) and the system libraries bpy needs.
# Idempotent: a second run only checks what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
LIBS="libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 libsm6 libice6 libxext6 libgl1 libegl1"
missing=""
for p in $LIBS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  echo "[setup] installing system libraries for bpy:$missing"
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi
stamp=.venv/.installed-$(cat requirements.txt requirements-train.txt | sha1sum | cut -c1-12)
if [ ! -f "$stamp" ]; then
  echo "[setup] creating .venv (pinned stack, about a minute)"
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip==25.1.1 >/dev/null 2>&1 || true
  .venv/bin/python -m pip install -q -r requirements.txt -r requirements-train.txt
  # mediapipe's declared deps pull opencv-contrib (clobbers cv2) and jax: install it alone.
  .venv/bin/python -m pip install -q --no-deps mediapipe==0.10.21
  rm -f .venv/.installed-*
  touch "$stamp"
fi
# BlazePose's bundled models, converted to ONNX (build artefacts, not committed; ~1.5 s).
if [ ! -f watch_blender/core/assets/blazepose/pose_landmark_full.onnx ] || [ ! -f watch_blender/core/assets/blazepose/pose_detection.onnx ]; then
  echo "[setup] converting BlazePose models to ONNX"
  .venv/bin/python -m scripts.convert_blazepose
fi
