"""Run directories are data, not code (issue 13): resuming never unpickles unless asked
(``--trust-run-dir``), corrupt or hand-edited state is one error line naming the file
(exit 2), a checkpoint is committed atomically, and the episode log agrees with the
checkpoint after a crash."""

import csv
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore.cli import main
from thzcore.train import (
    PaperTrainer,
    TD3Config,
    checkpoint,
)

TINY = dict(
    episodes=3, episode_steps=4, learning_starts=6, batch_size=8, buffer_size=64, outage_samples=256, checkpoint_every=1
)
TINY_ARGS = [
    "--episode-steps", "4", "--learning-starts", "6", "--batch-size", "8", "--buffer-size", "64",
    "--samples", "256", "--method", "mc", "--no-oracle", "--no-progress",
]  # fmt: skip


class _Planted:
    """Unpickling this creates the file ``path``: proof that a file was unpickled."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def make_run(run_dir: Path, episodes: int = 3) -> PaperTrainer:
    sc = thzcore.Scenario()
    tr = PaperTrainer(sc, TD3Config(**{**TINY, "episodes": episodes}), seed=0, run_dir=run_dir, progress=False)
    tr.set_topology(thzcore.random_topology(sc, 3, seed=1), np.array([75.0, 75.0, 80.0]))
    tr.train()
    return tr


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("run")
    make_run(d)
    return d


def copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def resume_cli(capsys, run_dir: Path, *extra: str) -> tuple:
    code = main(["train", "--resume", "--out", str(run_dir), "--episodes", "4", "--no-oracle", "--no-progress", *extra])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(code: int, err: str) -> str:
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("thz: error: "), err
    return err


# -- nothing is unpickled ------------------------------------------------------------------


def test_resume_ignores_planted_pickles_and_reads_only_data(tmp_path, saved_run, capsys):
    run = copy_run(saved_run, tmp_path / "run")
    marker = tmp_path / "pwned"
    for name in ("replay_buffer.pkl", "checkpoint.zip"):
        (run / name).write_bytes(pickle.dumps(_Planted(marker)))
    code, _, err = resume_cli(capsys, run)
    assert code == 0, err
    assert not marker.exists()
    state = json.loads((run / "state.json").read_text())
    assert len(state["episodes"]) == 4


def test_an_object_array_in_the_weights_is_refused_without_unpickling(tmp_path, saved_run, capsys):
    run = copy_run(saved_run, tmp_path / "run")
    marker = tmp_path / "pwned"
    ckpt = run / json.loads((run / "state.json").read_text())["checkpoint"]
    weights = dict(np.load(ckpt / "weights.npz"))
    first = next(iter(weights))
    weights[first] = np.array([_Planted(marker)], dtype=object)
    np.savez(ckpt / "weights.npz", **weights)  # numpy pickles the object array
    err = one_error_line(*resume_cli(capsys, run)[::2])
    assert str(ckpt / "weights.npz") in err and "not a readable array file" in err
    assert not marker.exists()


def _legacy_run(run: Path) -> None:
    """A run directory in the old format: stable-baselines3's zip and pickled buffer."""
    tr = make_run(run, episodes=2)
    tr.model.save(run / "checkpoint.zip")
    tr.model.save_replay_buffer(run / "replay_buffer.pkl")
    state = json.loads((run / "state.json").read_text())
    for key in ("checkpoint", "format", "sb3"):
        state.pop(key)
    (run / "state.json").write_text(json.dumps(state))
    for ckpt in run.glob("ckpt-*"):
        import shutil

        shutil.rmtree(ckpt)


def test_a_truncated_legacy_pickle_is_one_line_naming_the_file_even_when_trusted(tmp_path, capsys):
    run = tmp_path / "legacy"
    _legacy_run(run)
    pkl = run / "replay_buffer.pkl"
    pkl.write_bytes(pkl.read_bytes()[:50])
    err = one_error_line(*resume_cli(capsys, run, "--trust-run-dir")[::2])
    assert f"{pkl}: cannot be loaded" in err


def test_a_legacy_pickle_run_needs_trust_run_dir(tmp_path, capsys):
    run = tmp_path / "legacy"
    _legacy_run(run)
    err = one_error_line(*resume_cli(capsys, run)[::2])
    assert str(run / "checkpoint.zip") in err and "--trust-run-dir" in err
    code, _, err = resume_cli(capsys, run, "--trust-run-dir")
    assert code == 0, err
    state = json.loads((run / "state.json").read_text())
    # resumed from 2 episodes to 4, and now stored in the data-only format
    assert len(state["episodes"]) == 4 and state["checkpoint"].startswith("ckpt-")
    assert not (run / "checkpoint.zip").exists() and not (run / "replay_buffer.pkl").exists()


# -- corrupt or hand-edited state: one line naming the file, exit 2 ------------------------


def _edit_state(run: Path, edit) -> None:
    path = run / "state.json"
    path.write_text(edit(path.read_text()))


def _with(key, value):
    def edit(text):
        d = json.loads(text)
        d[key] = value
        return json.dumps(d)

    return edit


def _without(key):
    def edit(text):
        d = json.loads(text)
        del d[key]
        return json.dumps(d)

    return edit


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda t: "[]", "expected a JSON object, got a JSON list"),
        (lambda t: "{}", "missing key 'variant'"),
        (_without("scenario"), "missing key 'scenario'"),
        (lambda t: t[: len(t) // 2], "not valid JSON"),
        (lambda t: "\ufeff" + t[:-40], "not valid JSON"),
        (_with("episodes", "many"), "key 'episodes' holds str"),
        (_with("seed", True), "key 'seed' holds bool"),
        (_with("scenario", {"gamma_th_db": "three"}), "scenario: gamma_th_db must be a real number"),
        (_with("scenario", {"m_u": 10**30}), "scenario: m_u = 1000000000000000000000000000000 is out of range"),
        (_with("cfg", {"buffer_size": -1}), "cfg: buffer_size = -1 is out of range"),
        (_with("variant", "other"), "variant = 'other'"),
        (_with("checkpoint", "../../etc"), "checkpoint = '../../etc'"),
        (_with("checkpoint", "ckpt-999999"), "names checkpoint ckpt-999999, which is missing"),
        (_with("sbs", [[1, 2, 3]]), "sbs or start"),
    ],
    ids=[
        "list", "empty", "no-scenario", "truncated", "bom-truncated", "episodes-type", "seed-bool", "field-type",
        "huge-int", "cfg-range", "variant", "traversal", "missing-ckpt", "sbs-shape",
    ],
)  # fmt: skip
def test_corrupt_state_is_one_line_naming_the_file(tmp_path, saved_run, capsys, edit, words):
    run = copy_run(saved_run, tmp_path / "run")
    _edit_state(run, edit)
    err = one_error_line(*resume_cli(capsys, run)[::2])
    assert str(run / "state.json") in err and words in err, err


def test_a_state_file_with_a_utf8_bom_is_read(tmp_path, saved_run, capsys):
    run = copy_run(saved_run, tmp_path / "run")
    _edit_state(run, lambda t: "\ufeff" + t)
    code, _, err = resume_cli(capsys, run)
    assert code == 0, err


def _ckpt(run: Path) -> Path:
    return run / json.loads((run / "state.json").read_text())["checkpoint"]


@pytest.mark.parametrize(
    "damage, name, words",
    [
        (lambda p: p.write_bytes(p.read_bytes()[:100]), "weights.npz", "not a readable array file"),
        (lambda p: p.write_bytes(p.read_bytes()[:100]), "replay_buffer.npz", "not a readable array file"),
        (lambda p: p.unlink(), "replay_buffer.npz", "missing"),
        (lambda p: p.write_text("{"), "weights.json", "not valid JSON"),
        (lambda p: p.write_text('{"format": 2, "parameters": {"dict": []}}'), "weights.json", "expected the state of"),
    ],
    ids=["weights-truncated", "buffer-truncated", "buffer-missing", "layout-json", "layout-empty"],
)
def test_damaged_checkpoint_files_are_one_line_naming_the_file(tmp_path, saved_run, capsys, damage, name, words):
    run = copy_run(saved_run, tmp_path / "run")
    damage(_ckpt(run) / name)
    err = one_error_line(*resume_cli(capsys, run)[::2])
    assert str(_ckpt(run) / name) in err and words in err, err


def test_a_buffer_of_another_shape_names_the_array(tmp_path, saved_run, capsys):
    run = copy_run(saved_run, tmp_path / "run")
    path = _ckpt(run) / "replay_buffer.npz"
    arrays = dict(np.load(path))
    arrays["observations"] = np.zeros((64, 1, 5), dtype=np.float32)
    np.savez(path, **arrays)
    err = one_error_line(*resume_cli(capsys, run)[::2])
    assert str(path) in err and "observations has shape (64, 1, 5)" in err


def test_weights_of_another_network_name_the_tensor(tmp_path, capsys):
    run = tmp_path / "run"
    make_run(run, episodes=1)
    _edit_state(run, _with("cfg", {**json.loads((run / "state.json").read_text())["cfg"], "net_arch": [16, 8]}))
    err = one_error_line(*resume_cli(capsys, run)[::2])
    assert "weights.npz" in err and "policy tensor" in err and "expected (16," in err


# -- the buffer and the counters survive the round trip ------------------------------------


def test_replay_buffer_round_trips_and_a_smaller_one_keeps_the_latest(tmp_path):
    tr = make_run(tmp_path / "run", episodes=3)
    buf = tr.model.replay_buffer
    n = buf.pos
    back = PaperTrainer.resume(tmp_path / "run", progress=False)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(back.model.replay_buffer, name)[:n], getattr(buf, name)[:n])
    assert back.model._n_updates == tr.model._n_updates and back.model.num_timesteps == tr.model.num_timesteps
    small = PaperTrainer.resume(tmp_path / "run", progress=False, buffer_size=8)
    sb = small.model.replay_buffer
    assert sb.full and sb.pos == 0
    np.testing.assert_array_equal(sb.observations, buf.observations[n - 8 : n])


# -- atomic commit -------------------------------------------------------------------------


def _policy_weights(model) -> dict:
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def test_a_crash_before_the_commit_leaves_the_old_checkpoint(tmp_path, monkeypatch):
    run = tmp_path / "run"
    tr = make_run(run, episodes=2)
    before = _policy_weights(tr.model)
    old_state = (run / "state.json").read_text()
    # train on, then "crash" at the commit: the replacement of state.json
    tr.cfg = tr.cfg.replace(episodes=3)
    real_replace = os.replace

    def crash_on_state(src, dst):
        if Path(dst).name == "state.json":
            raise OSError("simulated crash")
        return real_replace(src, dst)

    monkeypatch.setattr(checkpoint.os, "replace", crash_on_state)
    with pytest.raises(OSError, match="simulated crash"):
        tr.train()
    monkeypatch.setattr(checkpoint.os, "replace", real_replace)
    assert (run / "state.json").read_text() == old_state
    back = PaperTrainer.resume(run, progress=False)
    assert len(back.history) == 2
    for k, v in _policy_weights(back.model).items():
        assert (v == before[k]).all(), k
    # the next good save removes the orphaned checkpoint directory
    back.cfg = back.cfg.replace(episodes=3)
    back.train()
    assert [p.name for p in run.glob("ckpt-*")] == [json.loads((run / "state.json").read_text())["checkpoint"]]
    assert not list(run.glob(".tmp-*"))


def test_a_crash_while_writing_the_checkpoint_leaves_the_old_one(tmp_path, monkeypatch):
    run = tmp_path / "run"
    tr = make_run(run, episodes=2)
    old_state = (run / "state.json").read_text()
    real_savez = np.savez
    calls = []

    def crash_on_buffer(fh, **arrays):
        calls.append(1)
        if "observations" in arrays:
            raise OSError("disk full")
        return real_savez(fh, **arrays)

    monkeypatch.setattr(checkpoint.np, "savez", crash_on_buffer)
    tr.cfg = tr.cfg.replace(episodes=3)
    with pytest.raises(OSError, match="disk full"):
        tr.train()
    monkeypatch.setattr(checkpoint.np, "savez", real_savez)
    assert calls and (run / "state.json").read_text() == old_state
    assert len(PaperTrainer.resume(run, progress=False).history) == 2


# -- the episode log after kill -9 ---------------------------------------------------------


def _episode_numbers(run: Path) -> list:
    with open(run / "episodes.csv", newline="") as fh:
        return [int(r["episode"]) for r in csv.DictReader(fh)]


def test_resume_truncates_the_episode_log_to_the_checkpoint(tmp_path, saved_run):
    run = copy_run(saved_run, tmp_path / "run")
    # what a crash between checkpoints leaves: rows the checkpoint does not have
    with open(run / "episodes.csv", "a", newline="") as fh:
        csv.writer(fh).writerows([[4, 16, 1.0, 0.1, 1, 2, 3], [5, 20, 1.0, 0.1, 1, 2, 3]])
    tr = PaperTrainer.resume(run, progress=False, episodes=5)
    assert _episode_numbers(run) == [1, 2, 3]
    tr.train()
    state = json.loads((run / "state.json").read_text())
    assert _episode_numbers(run) == [1, 2, 3, 4, 5] == [e["episode"] for e in state["episodes"]]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_episode_log_matches_the_checkpoint_after_kill_9_and_resume(tmp_path):
    run = tmp_path / "run"
    argv = ["train", "--random", "3", "--out", str(run), "--episodes", "400", "--checkpoint-every", "4", *TINY_ARGS]
    code = f"import sys; from thzcore.cli import main; sys.exit(main({argv!r}))"
    with subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.DEVNULL) as child:
        try:
            # wait until the log is ahead of the checkpoint (between two checkpoints)
            deadline = time.monotonic() + 240
            while time.monotonic() < deadline:
                time.sleep(0.05)
                try:
                    saved = len(json.loads((run / "state.json").read_text())["episodes"])
                    logged = len(_episode_numbers(run))
                except (OSError, ValueError, KeyError):
                    continue
                if saved >= 4 and logged > saved:
                    break
            else:
                pytest.fail("the run never got ahead of its checkpoint")
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=30)
        finally:
            child.kill()
    state = json.loads((run / "state.json").read_text())
    n = len(state["episodes"])
    target = n + 3
    res = subprocess.run(
        [
            sys.executable, "-c",
            "import sys; from thzcore.cli import main; sys.exit(main(%r))"
            % ["train", "--resume", "--out", str(run), "--episodes", str(target), "--no-oracle", "--no-progress"],
        ],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    state = json.loads((run / "state.json").read_text())
    assert _episode_numbers(run) == list(range(1, target + 1)) == [e["episode"] for e in state["episodes"]]


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def test_resume_with_a_budget_below_the_episodes_done_is_refused_and_changes_nothing(tmp_path, saved_run, capsys):
    run = copy_run(saved_run, tmp_path / "run")
    before = _snapshot(run)  # 3 episodes done
    code = main(["train", "--resume", "--out", str(run), "--episodes", "2", "--no-oracle", "--no-progress"])
    err = one_error_line(code, capsys.readouterr().err)
    assert "episodes = 2" in err and "at least 3" in err
    assert _snapshot(run) == before
    with pytest.raises(ValueError, match="episodes = 1 is out of range"):
        PaperTrainer.resume(run, progress=False, episodes=1)
    # the budget already done continues nothing but is not an error (the run is evaluated again)
    assert PaperTrainer.resume(run, progress=False, episodes=3).train()[-1]["episode"] == 3
