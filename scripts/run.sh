#!/usr/bin/env bash
# Set up a virtual environment, install cabledamp, and run the main job on the bundled defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install --quiet --upgrade pip
.venv/bin/pip install --quiet -e .
.venv/bin/cabledamp run "$@"
