# Setup, build, test and benchmark thzcore. Every target is idempotent.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup build test test-rust test-python run bench bench-rust bench-python clean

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

test-rust:
	cargo test --release

test-python: build
	$(PY) -m pytest -q

test: test-rust test-python

# The default job: a seeded random topology's outage, then the optimal hover point.
run: build
	$(VENV)/bin/thz outage --random 6 --seed 1

bench-rust:
	cargo bench --bench core

bench-python: build
	$(PY) benches/bench_outage.py

bench: bench-rust bench-python

clean:
	rm -rf target $(VENV) python/thzcore/_core*.so
