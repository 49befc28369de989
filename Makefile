# The two commands of the README: `make demo` (set up, run the main job) and `make test`.
# `make look` renders designs and runs the experts (about a minute).
# `make check-lerobot` builds the side environment .venv-lerobot (lerobot 0.4.4, torch 2.14.1: a
# few GB, minutes) and checks with lerobot's own loader and ACT that the LeRobot export loads.
.PHONY: setup demo look test lint check-lerobot

setup:
	bash scripts/setup.sh

demo: setup
	.venv/bin/magic run --config quick

look: setup
	.venv/bin/magic demo

test: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check . && .venv/bin/mypy && .venv/bin/python -m pytest -q

lint: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check .

check-lerobot: setup
	bash scripts/setup_lerobot.sh
	.venv/bin/python -m pytest -q -rs tests/envs/test_export_lerobot_loader.py
