# Two commands for a fresh Debian machine (Python 3.11, root): `make quickstart` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
RUN ?= runs/quickstart
APT_PACKAGES := libusb-1.0-0 libgl1 libgomp1

.PHONY: setup quickstart test lint bench clean

$(BIN)/recon-grasp: pyproject.toml
	@if command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(APT_PACKAGES); fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: a bare requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev,ray]'
	@touch $@

setup: $(BIN)/recon-grasp

quickstart: setup
	$(BIN)/recon-grasp run pipelines/quickstart.toml --run $(RUN)

test: setup
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: setup
	$(BIN)/python benchmarks/engine.py
	$(BIN)/python benchmarks/storage.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/evaluate.py

clean:
	rm -rf $(VENV) runs
