"""A run directory: model weights, replay buffer and run state, stored as data only.

What a run directory holds (all written by thzcore):

* ``state.json``: the run's scenario, topology, config and every episode, and the name
  of the current checkpoint directory. It is the commit record of a checkpoint.
* ``ckpt-NNNNNN/``: one checkpoint. ``weights.npz`` (the actor, the critics, their
  targets and both Adam states as plain arrays), ``weights.json`` (the layout of those
  arrays and the optimisers' scalar settings) and ``replay_buffer.npz`` (the buffer's
  arrays and its position).
* ``episodes.csv`` (one row per finished episode), ``tb/`` (TensorBoard), ``result.json``
  and figures.

Nothing in it is code. Loading reads JSON with ``json`` and arrays with
``numpy.load(allow_pickle=False)``, checks every name, shape and type against the model
that the saved config builds, and reports a corrupt or hand-edited file as one
``ValueError`` naming the file. No pickle is ever read unless the caller passes
``trust=True`` (``--trust-run-dir``) for a run directory in the old format of
stable-baselines3 (``checkpoint.zip``, ``replay_buffer.pkl``), whose loading executes
code stored in those files.

A checkpoint is committed atomically: its directory is written completely under a
temporary name and renamed, then ``state.json`` is replaced in one ``os.replace``; only
then are older checkpoint directories removed. A crash at any point leaves either the
old or the new checkpoint with its matching state, never a mix. ``episodes.csv`` is
appended as episodes finish; on resume it is rewritten from the checkpoint's episodes,
so after a crash (even ``kill -9``) the log again agrees with the checkpoint.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..scenario import Scenario
    from .config import FullConfig, TD3Config

STATE = "state.json"
EPISODES = "episodes.csv"
WEIGHTS = "weights.npz"
LAYOUT = "weights.json"
BUFFER = "replay_buffer.npz"
FORMAT = 2
"""Version of the run-directory layout (1: stable-baselines3's pickles)."""

LEGACY_MODEL = "checkpoint.zip"
LEGACY_BUFFER = "replay_buffer.pkl"
MODEL = LEGACY_MODEL  # kept for callers that test for the old layout

_CHECKPOINT_NAME = re.compile(r"ckpt-\d{6}")
_EPISODE_COLUMNS = ["episode", "timesteps", "reward", "final_outage", "x", "y", "z"]
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")

RUN_FILES = (STATE, EPISODES, "result.json", LEGACY_MODEL, LEGACY_BUFFER)


class RunDirError(ValueError):
    """A run directory whose content is missing, corrupt or not what thzcore wrote."""


def _fail(path: Path, what: str) -> RunDirError:
    return RunDirError(f"{path}: {what}")


# -- writing ------------------------------------------------------------------------------


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_durably(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def replace_atomically(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` through a temporary file and one ``os.replace``."""
    tmp = path.with_name(f".tmp-{path.name}-{os.getpid()}")
    _write_durably(tmp, data)
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _checkpoints(run_dir: Path) -> list[Path]:
    return sorted(p for p in run_dir.iterdir() if p.is_dir() and _CHECKPOINT_NAME.fullmatch(p.name))


def _encode(obj: Any, key: str, arrays: dict[str, Any]) -> Any:
    """A JSON skeleton of a (nested) state dict; every tensor goes to ``arrays[key]``."""
    import torch

    if isinstance(obj, torch.Tensor):
        arrays[key] = obj.detach().cpu().numpy()
        return {"array": key}
    if isinstance(obj, dict):
        return {"dict": [[k, _encode(v, f"{key}/{k}", arrays)] for k, v in obj.items()]}
    if isinstance(obj, (list, tuple)):
        return {
            "tuple" if isinstance(obj, tuple) else "list": [_encode(v, f"{key}/{i}", arrays) for i, v in enumerate(obj)]
        }
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return {"value": obj}
    raise TypeError(f"cannot store {type(obj).__name__} at {key} in a checkpoint")


def _buffer_arrays(buffer: Any) -> dict[str, Any]:
    arrays = {name: getattr(buffer, name) for name in _BUFFER_ARRAYS if getattr(buffer, name, None) is not None}
    arrays["position"] = np.array([int(buffer.pos), int(bool(buffer.full))], dtype=np.int64)
    return arrays


def save(run_dir: Path, model: Any, state: dict[str, Any]) -> None:
    """Writes the model's weights, its replay buffer and ``state`` (JSON-ready) as one
    checkpoint of ``run_dir``, committed by the replacement of ``state.json``."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    existing = _checkpoints(run_dir)
    number = int(existing[-1].name[5:]) + 1 if existing else 1
    name = f"ckpt-{number:06d}"
    tmp = run_dir / f".tmp-{name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    arrays: dict[str, Any] = {}
    layout = {"format": FORMAT, "parameters": _encode(model.get_parameters(), "p", arrays)}
    with open(tmp / WEIGHTS, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    _write_durably(tmp / LAYOUT, json.dumps(layout).encode())
    with open(tmp / BUFFER, "wb") as fh:
        np.savez(fh, **_buffer_arrays(model.replay_buffer))
        fh.flush()
        os.fsync(fh.fileno())
    _fsync_dir(tmp)
    os.replace(tmp, run_dir / name)
    _fsync_dir(run_dir)
    record = {
        **state,
        "format": FORMAT,
        "checkpoint": name,
        "num_timesteps": int(model.num_timesteps),
        "sb3": {"n_updates": int(model._n_updates), "episode_num": int(model._episode_num)},
    }
    replace_atomically(run_dir / STATE, json.dumps(record, indent=1, allow_nan=False).encode())  # the commit
    for old in existing:
        shutil.rmtree(old, ignore_errors=True)
    for leftover in run_dir.glob(".tmp-ckpt-*"):
        shutil.rmtree(leftover, ignore_errors=True)
    for legacy in (LEGACY_MODEL, LEGACY_BUFFER):
        (run_dir / legacy).unlink(missing_ok=True)


def holds_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` has a checkpoint or an episode log of an earlier run."""
    return any((Path(run_dir) / f).exists() for f in (STATE, EPISODES))


def clear(run_dir: Path) -> None:
    """Removes an earlier run's files (not the directory's other contents)."""
    run_dir = Path(run_dir)
    for f in RUN_FILES:
        (run_dir / f).unlink(missing_ok=True)
    shutil.rmtree(run_dir / "tb", ignore_errors=True)
    if run_dir.is_dir():
        for p in _checkpoints(run_dir) + list(run_dir.glob(".tmp-ckpt-*")):
            shutil.rmtree(p, ignore_errors=True)


def rewrite_episode_log(run_dir: Path, episodes: list[dict[str, Any]], variant: str = "paper") -> None:
    """Replaces ``episodes.csv`` with the rows of ``episodes`` (the checkpoint's), so the
    log never holds an episode the checkpoint does not (after a crash, those are re-run)."""
    if variant == "full":
        lines = [FULL_EPISODE_COLUMNS] + [[e[k] for k in FULL_EPISODE_COLUMNS] for e in episodes]
    else:
        lines = [_EPISODE_COLUMNS] + [
            [e["episode"], e["timesteps"], e["reward"], e["final_outage"], *e["position"]] for e in episodes
        ]
    import io

    buf = io.StringIO()
    csv.writer(buf).writerows(lines)
    replace_atomically(Path(run_dir) / EPISODES, buf.getvalue().encode())


# -- reading ------------------------------------------------------------------------------

_REQUIRED = {
    "variant": str,
    "seed": int,
    "scenario": dict,
    "episodes": list,
    "num_timesteps": int,
}
_REQUIRED_PAPER = {"cfg": dict, "outage_seed": int, "sbs": list, "start": list, "topology_index": int}
_REQUIRED_FULL = {"full_cfg": dict}
_EPISODE_KEYS = {
    "episode": int,
    "timesteps": int,
    "reward": (int, float),
    "final_outage": (int, float),
    "position": list,
}
# the full variant's episodes end in any of its env copies (thzcore.train.full.VecEpisodeRecorder)
_FULL_EPISODE_KEYS = {
    "episode": int,
    "timesteps": int,
    "copy": int,
    "steps": int,
    "reward": (int, float),
    "final_outage": (int, float),
}
FULL_EPISODE_COLUMNS = list(_FULL_EPISODE_KEYS)


def _check_keys(path: Path, data: dict[str, Any], required: dict[str, Any], where: str = "") -> None:
    for key, kind in required.items():
        if key not in data:
            raise _fail(path, f"missing key {where}{key!r}; not a state file thzcore wrote")
        value = data[key]
        if isinstance(value, bool) and kind is not bool or not isinstance(value, kind):
            raise _fail(path, f"key {where}{key!r} holds {type(value).__name__} {value!r:.60}; expected {_kind(kind)}")


def _kind(kind: Any) -> str:
    names = {int: "an integer", float: "a number", str: "a string", dict: "a JSON object", list: "a JSON array"}
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def load_state(run_dir: Path) -> dict[str, Any] | None:
    """The run state of ``run_dir`` (None when there is none), checked key by key."""
    path = Path(run_dir) / STATE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise _fail(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise _fail(path, f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    if not isinstance(data, dict):
        raise _fail(path, f"expected a JSON object, got a JSON {type(data).__name__}")
    _check_keys(path, data, _REQUIRED)
    if data["variant"] not in ("paper", "full"):
        raise _fail(path, f"variant = {data['variant']!r}; expected 'paper' or 'full'")
    paper = data["variant"] == "paper"
    _check_keys(path, data, _REQUIRED_PAPER if paper else _REQUIRED_FULL)
    for k, e in enumerate(data["episodes"]):
        if not isinstance(e, dict):
            raise _fail(path, f"episodes[{k}] is not a JSON object")
        _check_keys(path, e, _EPISODE_KEYS if paper else _FULL_EPISODE_KEYS, where=f"episodes[{k}].")
        if paper and len(e["position"]) != 3:
            raise _fail(path, f"episodes[{k}].position has {len(e['position'])} entries; expected 3")
    return data


def scenario_of(run_dir: Path, state: dict[str, Any]) -> Scenario:
    """The saved Scenario; a bad field is reported with the file."""
    from ..scenario import Scenario

    try:
        scenario: Scenario = Scenario.from_dict(state["scenario"])
        return scenario
    except (TypeError, ValueError) as exc:
        raise _fail(Path(run_dir) / STATE, f"scenario: {exc}") from None


def config_of(run_dir: Path, state: dict[str, Any], changes: dict[str, Any] | None = None) -> TD3Config:
    """The saved TD3Config with ``changes`` applied; a bad saved field is reported with the file."""
    from .config import TD3Config

    try:
        cfg = TD3Config.from_dict(state["cfg"])
    except (TypeError, ValueError) as exc:
        raise _fail(Path(run_dir) / STATE, f"cfg: {exc}") from None
    topology = state.get("topology_index", 0)
    done = sum(1 for e in state["episodes"] if e.get("topology", 0) == topology)
    _refuse_budget_below_done(run_dir, changes, "episodes", done, "episodes on its topology")
    return cfg.replace(**(changes or {}))


def _refuse_budget_below_done(run_dir: Path, changes: dict[str, Any] | None, field: str, done: int, what: str) -> None:
    """A resumed run's budget ``field`` may grow or stay, never drop below the work already
    done: the run would not train and its checkpoint would record a budget it has exceeded."""
    asked = (changes or {}).get(field)
    if isinstance(asked, int) and not isinstance(asked, bool) and asked < done:
        raise ValueError(
            f"{field} = {asked} is out of range for resuming {run_dir}: it has done {done} {what}; "
            f"allowed at least {done} (the saved run is left as it is)"
        )


def full_config_of(run_dir: Path, state: dict[str, Any], changes: dict[str, Any] | None = None) -> FullConfig:
    """The saved FullConfig of a ``--variant full`` run with ``changes`` applied; a bad saved
    field is reported with the file."""
    from .config import FullConfig

    try:
        cfg = FullConfig.from_dict(state["full_cfg"])
    except (TypeError, ValueError) as exc:
        raise _fail(Path(run_dir) / STATE, f"full_cfg: {exc}") from None
    _refuse_budget_below_done(run_dir, changes, "total_timesteps", int(state["num_timesteps"]), "env steps")
    return cfg.replace(**(changes or {}))


def _checkpoint_dir(run_dir: Path, state: dict[str, Any]) -> Path:
    path = Path(run_dir) / STATE
    name = state.get("checkpoint")
    if not isinstance(name, str) or not _CHECKPOINT_NAME.fullmatch(name):
        raise _fail(path, f"checkpoint = {name!r}; expected the name of a ckpt-NNNNNN directory")
    ckpt = Path(run_dir) / name
    if not ckpt.is_dir():
        raise _fail(path, f"names checkpoint {name}, which is missing from {run_dir}")
    return ckpt


def _read_npz(path: Path) -> dict[str, Any]:
    try:
        # our own handle: np.load leaves its file open when the archive is unreadable
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise _fail(path, "missing") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        # truncated, not a zip, or an array that needs pickle (object dtype)
        raise _fail(path, f"not a readable array file ({' '.join(str(exc).split()) or type(exc).__name__})") from None


def _decode(node: Any, arrays: dict[str, Any], path: Path) -> Any:
    import torch

    if not isinstance(node, dict) or len(node) != 1:
        raise _fail(path, f"unexpected entry {node!r:.80}")
    ((tag, value),) = node.items()
    if tag == "array":
        if value not in arrays:
            raise _fail(path, f"names array {value!r}, which is missing from {WEIGHTS}")
        return torch.from_numpy(np.array(arrays[value]))
    if tag == "dict" and isinstance(value, list) and all(isinstance(p, list) and len(p) == 2 for p in value):
        return {k: _decode(v, arrays, path) for k, v in value}
    if tag in ("list", "tuple") and isinstance(value, list):
        items = [_decode(v, arrays, path) for v in value]
        return tuple(items) if tag == "tuple" else items
    if tag == "value" and (value is None or isinstance(value, (bool, int, float, str))):
        return value
    raise _fail(path, f"unexpected entry {node!r:.80}")


def _load_weights(model: Any, ckpt: Path, device: str) -> None:
    layout_path = ckpt / LAYOUT
    try:
        layout = json.loads(layout_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _fail(layout_path, "missing") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise _fail(layout_path, f"not valid JSON ({exc})") from None
    if not isinstance(layout, dict) or layout.get("format") != FORMAT or "parameters" not in layout:
        raise _fail(layout_path, f"not a format-{FORMAT} weights layout")
    arrays = _read_npz(ckpt / WEIGHTS)
    params = _decode(layout["parameters"], arrays, layout_path)
    expected = set(model._get_torch_save_params()[0])
    if not isinstance(params, dict) or set(params) != expected:
        got = sorted(params) if isinstance(params, dict) else type(params).__name__
        raise _fail(layout_path, f"holds {got}; expected the state of {sorted(expected)}")
    # shapes first, so a mismatch (another net_arch, a hand-edited file) names the tensor
    for name, tensor in model.policy.state_dict().items():
        saved = params["policy"].get(name) if isinstance(params["policy"], dict) else None
        if saved is None or tuple(saved.shape) != tuple(tensor.shape) or saved.dtype != tensor.dtype:
            have = "missing" if saved is None else f"{tuple(saved.shape)} {saved.dtype}"
            raise _fail(ckpt / WEIGHTS, f"policy tensor {name}: {have}, expected {tuple(tensor.shape)} {tensor.dtype}")
    try:
        model.set_parameters(params, exact_match=True, device=device)
    except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise _fail(ckpt / WEIGHTS, f"does not fit the model: {' '.join(str(exc).split())[:300]}") from None


def _restore_buffer(buffer: Any, ckpt: Path) -> None:
    """Copies the saved transitions into the model's (fresh) buffer, most recent last; a
    buffer of another size keeps the most recent transitions that fit."""
    path = ckpt / BUFFER
    saved = _read_npz(path)
    if "position" not in saved or saved["position"].shape != (2,):
        raise _fail(path, "has no position record")
    pos, full = int(saved["position"][0]), bool(saved["position"][1])
    names = [n for n in _BUFFER_ARRAYS if getattr(buffer, n, None) is not None]
    size = None
    for n in names:
        if n not in saved:
            raise _fail(path, f"has no array {n!r}")
        a, want = saved[n], getattr(buffer, n)
        if a.ndim != want.ndim or a.shape[1:] != want.shape[1:] or a.dtype != want.dtype:
            raise _fail(
                path,
                f"{n} has shape {a.shape} {a.dtype}; expected (N, {', '.join(map(str, want.shape[1:]))}) {want.dtype}",
            )
        if size is None:
            size = a.shape[0]
        elif a.shape[0] != size:
            raise _fail(path, f"{n} has {a.shape[0]} rows; the other arrays have {size}")
    if size is None or not 0 <= pos < max(size, 1) or (pos == 0 and full and size == 0):
        raise _fail(path, f"position {pos} is outside the buffer of {size}")
    order = np.r_[pos:size, 0:pos] if full else np.arange(pos)
    keep = order[-buffer.buffer_size :] if len(order) else order
    for n in names:
        getattr(buffer, n)[: len(keep)] = saved[n][keep]
    buffer.pos = len(keep) % buffer.buffer_size
    buffer.full = len(keep) == buffer.buffer_size


def load_model(
    run_dir: Path,
    env: Any,
    cfg: TD3Config | None = None,
    seed: int = 0,
    device: str = "cpu",
    torch_threads: int = 1,
    trust: bool = False,
    state: dict[str, Any] | None = None,
    build: Callable[[str], Any] | None = None,
) -> Any:
    """The TD3 model of the checkpoint in ``run_dir``, attached to ``env``, with its replay
    buffer. ``cfg`` (the run's TD3Config) rebuilds the networks, or ``build(tensorboard_log)``
    when given (the full variant's own model); ``trust`` allows the old pickle format (see
    the module docs)."""
    import torch

    run_dir = Path(run_dir)
    torch.set_num_threads(torch_threads)
    state = load_state(run_dir) if state is None else state
    if state is None or "checkpoint" not in state:
        return _load_legacy(run_dir, env, device, trust)
    from .algorithm1 import make_td3

    ckpt = _checkpoint_dir(run_dir, state)
    tb = str(run_dir / "tb")
    if build is not None:
        model = build(tb)
    else:
        model = make_td3(env, config_of(run_dir, state) if cfg is None else cfg, seed, tensorboard_log=tb)
    _load_weights(model, ckpt, device)
    _restore_buffer(model.replay_buffer, ckpt)
    model.num_timesteps = int(state["num_timesteps"])
    counters = state.get("sb3", {})
    model._n_updates = int(counters.get("n_updates", 0)) if isinstance(counters, dict) else 0
    model._episode_num = int(counters.get("episode_num", 0)) if isinstance(counters, dict) else 0
    return model


def _load_legacy(run_dir: Path, env: Any, device: str, trust: bool) -> Any:
    """stable-baselines3's own files: unpickles them, so only with ``trust``."""
    if not (run_dir / LEGACY_MODEL).exists():
        raise RunDirError(f"resume: no checkpoint in {run_dir} (expected {STATE} naming a ckpt-NNNNNN directory)")
    if not trust:
        raise RunDirError(
            f"{run_dir / LEGACY_MODEL}: a checkpoint in the old pickle format of stable-baselines3; loading it "
            "runs code stored in the file. Pass --trust-run-dir (trust=True) only if you made this run directory"
        )
    from stable_baselines3 import TD3

    # Trusted, but it may still be truncated or damaged: one error naming the file.
    path = run_dir / LEGACY_MODEL
    try:
        # our own handles: stable-baselines3 leaves its file open when loading fails
        with open(path, "rb") as fh:
            model = TD3.load(fh, env=env, device=device)
        path = run_dir / LEGACY_BUFFER
        if path.exists():
            with open(path, "rb") as fh:
                model.load_replay_buffer(fh)
    except Exception as exc:  # zipfile, pickle, torch and SB3 errors alike
        raise _fail(path, f"cannot be loaded ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    return model
