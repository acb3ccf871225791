# Setup, build, test and benchmark thzcore. Every target is idempotent.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup build test test-rust test-python run bench bench-rust bench-python clean

# The venv with maturin; the package's own dependencies (pyproject.toml, extras
# train, dev and sweep: torch and ray among them, installed once into the venv) come with `build`.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip "maturin>=1.7,<2"
	touch $(STAMP)

setup: $(STAMP)

# Release build of the extension into the venv (a stale .so from an old layout is removed first).
build: $(STAMP)
	rm -f python/thzcore/_core*.so
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --extras train,dev,sweep

test-rust:
	cargo test --release

test-python: build
	$(PY) -m pytest -q

test: test-rust test-python

# The main job with the built-in defaults: Algorithm 1 (TD3) on a seeded topology,
# compared with the oracle optimum; results and figures in runs/paper-seed0/ (replaced on each run).
run: build
	$(VENV)/bin/thz train --overwrite

bench-rust:
	cargo bench --bench core

bench-python: build
	$(PY) benches/bench_outage.py
	$(PY) benches/bench_quadrature.py --skip-agreement
	$(PY) benches/bench_env.py

bench: bench-rust bench-python

clean:
	rm -rf target $(VENV) python/thzcore/_core*.so
