# The two commands of the README: `make demo` (set up, run the main job) and `make test`.
.PHONY: setup demo test lint

setup:
	bash scripts/setup.sh

demo: setup
	.venv/bin/magic demo

test: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check envs optimize tests/envs examples bench
	.venv/bin/python -m pytest -q

lint: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check .
