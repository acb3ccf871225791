# Setup, build, test and benchmark thzcore. Every target is idempotent.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup build lint lint-rust lint-python test test-rust test-python run bench bench-rust bench-python clean

# The venv with maturin; the package's own dependencies (pyproject.toml, extras
# train and dev: torch among them, installed once into the venv) come with `build`.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip "maturin>=1.7,<2"
	touch $(STAMP)

setup: $(STAMP)

# Release build of the extension into the venv (a stale .so from an old layout is removed first).
build: $(STAMP)
	rm -f python/thzcore/_core*.so
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --extras train,dev

# The lint gate (CI runs it before the tests; .pre-commit-config.yaml mirrors it).
# clippy runs twice: the pure core, and the core with the Python bindings.
lint-rust:
	cargo fmt --check
	cargo clippy --all-targets -- -D warnings
	PYO3_PYTHON=$(abspath $(PY)) cargo clippy --all-targets --features python -- -D warnings

# mypy and stubtest read the built extension, so they come after `build`.
lint-python: build
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy
	$(PY) -m mypy.stubtest thzcore._core

lint: lint-rust lint-python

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
