# Setup, build, test and benchmark thzcore. Every target is idempotent.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup lock build lint lint-rust lint-python test test-rust test-python mutants mutants-python mutants-rust run bench bench-rust bench-python clean

# The venv with the recorded stack: every Python dependency of the package and of its
# extras train, dev and sweep (torch and ray among them), pinned in requirements/lock.txt (`make lock`
# writes it from pyproject.toml), so test results come from a known set of versions.
$(STAMP): pyproject.toml requirements/lock.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements/lock.txt
	touch $(STAMP)

setup: $(STAMP)

# Re-resolves the lock from pyproject.toml for Python 3.11 on x86-64 Linux (CI's platform).
lock: $(STAMP)
	cd requirements && ../$(PY) -m uv pip compile ../pyproject.toml --extra train --extra dev --extra sweep \
		--python-version 3.11 --python-platform x86_64-unknown-linux-gnu \
		--custom-compile-command "make lock" -o lock.txt

# Release build of the extension into the venv (a stale .so from an old layout is removed first).
build: $(STAMP)
	rm -f python/thzcore/_core*.so
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --extras train,dev,sweep

# The lint gate (CI runs it before the tests; .pre-commit-config.yaml mirrors it).
# clippy runs twice: the pure core, and the core with the Python bindings (pyo3's build
# script needs an interpreter, the system's: the venv need not exist yet).
lint-rust:
	cargo fmt --check
	cargo clippy --all-targets -- -D warnings
	PYO3_PYTHON="$$(command -v $(PYTHON))" cargo clippy --all-targets --features python -- -D warnings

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

# On demand, not in CI (tens of minutes): every hand-made mutant must make its named tests
# fail, then cargo-mutants mutates the pure core (.cargo/mutants.toml; MUTANTS_ARGS narrows
# it, e.g. MUTANTS_ARGS="--file rust/scenario.rs"). Survivors are listed, not hidden.
mutants: mutants-python mutants-rust

mutants-python: build
	$(PY) scripts/mutants.py

mutants-rust:
	cargo mutants --version >/dev/null 2>&1 || cargo install --locked cargo-mutants
	cargo mutants $(MUTANTS_ARGS)

# The main job with the built-in defaults: Algorithm 1 (TD3) on a seeded topology,
# compared with the oracle optimum; results and figures in runs/paper-seed0/ (replaced on each run).
run: build
	$(VENV)/bin/thz train --overwrite

bench-rust:
	cargo bench --bench core
	cargo bench --bench allocate

bench-python: build
	$(PY) benches/bench_outage.py
	$(PY) benches/bench_quadrature.py --skip-agreement
	$(PY) benches/bench_env.py

bench: bench-rust bench-python

clean:
	rm -rf target $(VENV) python/thzcore/_core*.so
