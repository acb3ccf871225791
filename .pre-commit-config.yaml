# The lint gate of `make lint` (and CI), run on commit: `pre-commit install` once.
# Local hooks use the project's own .venv (make setup build) and toolchain, so the
# versions are the ones CI uses.
repos:
  - repo: local
    hooks:
      - id: cargo-fmt
        name: cargo fmt --check
        entry: cargo fmt --check
        language: system
        types: [rust]
        pass_filenames: false
      - id: cargo-clippy
        name: cargo clippy (core, and with the python feature)
        entry: bash -c 'cargo clippy --all-targets -- -D warnings && PYO3_PYTHON=$PWD/.venv/bin/python cargo clippy --all-targets --features python -- -D warnings'
        language: system
        types: [rust]
        pass_filenames: false
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/python -m ruff check
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/python -m ruff format --check
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy --strict (thzcore)
        entry: .venv/bin/python -m mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
      - id: stubtest
        name: stubtest thzcore._core (needs a current `make build`)
        entry: .venv/bin/python -m mypy.stubtest thzcore._core
        language: system
        files: ^(rust/|python/thzcore/_core\.pyi$)
        pass_filenames: false
