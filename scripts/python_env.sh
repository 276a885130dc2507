#!/usr/bin/env bash
# Makes the Python environment .venv (the snapshot reader, the figures and the
# measures) and installs requirements.txt into it; a second run only checks it.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/pip install -q -r requirements.txt
