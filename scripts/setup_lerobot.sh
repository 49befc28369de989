#!/usr/bin/env bash
# Builds .venv-lerobot, the side environment of `make check-lerobot`: lerobot 0.4.4 with torch
# 2.14.1 on Python 3.11, pinned by requirements-lerobot.txt (about 7 GB, a few minutes on a fresh
# machine: torch's CUDA build and its NVIDIA libraries). morphgym is not installed there: the test
# hands it the export and the source's arrays as files. Safe to rerun: skipped when done.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
pins=requirements-lerobot.txt
[ -x .venv-lerobot/bin/python ] || "$PYTHON" -m venv .venv-lerobot
stamp=.venv-lerobot/.installed
want=$(sha1sum < "$pins" | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup-lerobot: installing lerobot and torch into .venv-lerobot (a few GB, minutes)"
  # lerobot's own requirements pin an older torch than the pins here: its dependencies come from
  # the file, then lerobot itself without them.
  .venv-lerobot/bin/python -m pip install -q -r <(grep -v '^lerobot==' "$pins")
  .venv-lerobot/bin/python -m pip install -q --no-deps "$(grep '^lerobot==' "$pins")"
  echo "$want" > "$stamp"
fi
