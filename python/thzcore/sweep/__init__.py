"""Parameter sweeps: ``thz sweep SPEC.toml`` and :func:`run`, on Ray or in this process.

A spec (TOML, see :mod:`.spec`) names a task (:data:`TASKS`), fixed inputs and axes
over Scenario fields, topology seeds, task parameters (training seeds among them)
and TD3Config fields, combined as a product or a zip. Every grid point is one task;
rows stream into a journal and a Parquet table (:mod:`.store`), keyed by a hash of
the task's inputs, so a rerun computes only what is missing. Needs the ``sweep``
extra (pyarrow; Ray for the default backend).
"""

from . import tasks as _builtin_tasks  # noqa: F401  (registers them)
from .registry import TASKS, TaskContext, task
from .runner import BACKENDS, SweepInterrupted, SweepResult, run
from .spec import SpecError, SweepSpec, describe_tasks, load_spec, plan

__all__ = [
    "BACKENDS",
    "TASKS",
    "SpecError",
    "SweepInterrupted",
    "SweepResult",
    "SweepSpec",
    "TaskContext",
    "describe_tasks",
    "load_spec",
    "plan",
    "run",
    "task",
]
