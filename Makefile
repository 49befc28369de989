# The two commands of the README: `make demo` (set up, run the main job) and `make test`.
# `make look` renders designs and runs the experts (about a minute).
.PHONY: setup demo look test lint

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
