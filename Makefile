# The README's commands are these targets; CI runs `make lint test`.
PY := .venv/bin/python
STAMP := .venv/.installed

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

# torch first and pinned: the CPU build on this machine's disk (an open range would pull a CUDA build).
$(STAMP): pyproject.toml
	test -x $(PY) || python3.11 -m venv .venv || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	.venv/bin/uavugv demo

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/mypy

bench: $(STAMP)
	.venv/bin/uavugv bench transport --json

clean:
	rm -rf .venv build *.egg-info .pytest_cache .mypy_cache .ruff_cache
