#!/usr/bin/env bash
# The one test command: installs what the tests need on a fresh machine (Python venv with torch,
# npm packages, Debian chromium), then runs pytest, vitest and the headless-browser tests.
# Usage: scripts/test.sh [--no-browser]
set -euo pipefail
cd "$(dirname "$0")/.."
browser=1
[ "${1:-}" = "--no-browser" ] && browser=0

step() { printf '\n==> %s\n' "$*"; }

step "Python environment (.venv, torch, the actformer package)"
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! .venv/bin/python -c "import actformer, torch, onnxruntime, pytest, hypothesis" 2>/dev/null || [ ! -x .venv/bin/ruff ]; then
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e "export[test]"
fi

step "Node packages (npm ci)"
if [ ! -d node_modules ] || [ package-lock.json -nt node_modules/.package-lock.json ]; then
  # onnxruntime-node (used only by the benchmark) must not download binaries at install time
  ONNXRUNTIME_NODE_INSTALL=skip npm ci --no-audit --no-fund
fi

if [ "$browser" = 1 ] && ! command -v chromium >/dev/null 2>&1; then
  step "Debian chromium for the browser tests"
  if [ "$(id -u)" = 0 ]; then
    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium
  else
    sudo apt-get update -q && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium
  fi
fi

step "lint (ruff for Python; biome and tsc for TypeScript)"
.venv/bin/ruff check
npm run lint

step "pytest (Python: networks, training, data, evaluation, export contract)"
.venv/bin/python -m pytest tests/python -q -p no:cacheprovider

step "vitest (TypeScript in Node: onnxruntime-web WASM, noise, exporters, golden fixtures)"
npm test

if [ "$browser" = 1 ]; then
  step "browser tests (headless Chromium: WASM and WebGPU, page, URL state, downloads)"
  npm run test:e2e
fi
