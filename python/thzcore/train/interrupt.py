"""The Ctrl-C of a training run, importable without the learning stack (``thz fly
--policy`` catches it without torch or gymnasium installed)."""

from __future__ import annotations

from pathlib import Path


class TrainingInterrupted(Exception):
    """Ctrl-C during training; the checkpoint was saved first."""

    def __init__(self, run_dir: Path | None):
        super().__init__(f"training interrupted; checkpoint saved in {run_dir}" if run_dir else "training interrupted")
        self.run_dir = run_dir
