#!/usr/bin/env bash
# Set up a virtual environment, install cabledamp with its test extras, lint (ruff, the import
# layers of .importlinter), and run the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install --quiet --upgrade pip
.venv/bin/pip install --quiet -e '.[test]'
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/lint-imports
# the test files spread over one process a core (up to 4), each file in one process (its
# module fixtures built once)
.venv/bin/python -m pytest -n auto --maxprocesses 4 --dist loadfile "$@"
# the tests that compare numbers across machines once more with another CPU's BLAS kernels
# (OpenBLAS picks them by OPENBLAS_CORETYPE): no outcome may hinge on the last bits
OPENBLAS_CORETYPE=Zen .venv/bin/python -m pytest -q -n auto --maxprocesses 4 --dist loadfile \
  tests/test_refit.py tests/test_codegen_check.py
