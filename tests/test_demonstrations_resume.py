"""The demonstrations' labelling is incremental: the labels done so far survive Ctrl-C (and
errors), a new labelling in the same run directory continues after them, and the result is
that of an uninterrupted labelling bit for bit; another run's partial file is ignored, a
corrupt one is a ValueError naming it."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import thzcore
from thzcore.train import demonstrations as demo

SC = thzcore.Scenario()
FIELDS = ("seeds", "counts", "sbs", "points", "outages")
SEED = 3  # a training seed of its own (other tests label seeds 0 and 1)


@pytest.fixture(scope="module")
def uninterrupted():
    """The labels of the first 5 demonstration topologies of SEED, labelled in one go
    without a partial file (the path every earlier run took)."""
    return demo.label(SC, demo.demonstration_seeds(SEED, 5))


def _assert_same(a, b):
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x, y), name  # bit for bit (no NaN in labels)


def _counting_refine(monkeypatch, fail_at=None, error=KeyboardInterrupt, on_call=None):
    """Replaces the labeller's refine by a counting wrapper that raises ``error`` at call
    ``fail_at`` (1-based) and calls ``on_call(n)`` before each call."""
    real = demo.refine
    calls = [0]

    def refine(*args, **kwargs):
        calls[0] += 1
        if on_call is not None:
            on_call(calls[0])
        if calls[0] == fail_at:
            raise error()
        return real(*args, **kwargs)

    monkeypatch.setattr(demo, "refine", refine)
    return calls


def _partial_count(path):
    with np.load(path, allow_pickle=False) as z:
        return len(z["seeds"])


def test_ctrl_c_keeps_the_labels_done_and_the_resume_labels_only_the_rest(tmp_path, monkeypatch, uninterrupted):
    run = tmp_path / "run"
    calls = _counting_refine(monkeypatch, fail_at=3)
    with pytest.raises(KeyboardInterrupt):
        demo.load_or_label(run, SC, SEED, 5, "exact3d")
    assert calls[0] == 3 and not (run / demo.DEMO_FILE).exists()
    assert _partial_count(run / demo.PARTIAL_FILE) == 2  # saved on the interrupt, not only every 10 s

    calls = _counting_refine(monkeypatch)
    resumed = demo.load_or_label(run, SC, SEED, 5, "exact3d")
    assert calls[0] == 3  # topologies 3, 4 and 5 only
    _assert_same(resumed, uninterrupted)
    _assert_same(demo.read(run / demo.DEMO_FILE, SC, demo.demonstration_seeds(SEED, 5), "exact3d"), uninterrupted)
    assert not (run / demo.PARTIAL_FILE).exists()


def test_the_partial_labels_are_saved_as_they_go_and_an_error_keeps_them(tmp_path, monkeypatch, uninterrupted):
    """With a save after every label (PARTIAL_EVERY_S = 0) the file holds every label done
    before each refine call; an error (not only Ctrl-C) keeps them; a resume for a larger
    count continues from the same prefix."""
    path = tmp_path / demo.PARTIAL_FILE
    monkeypatch.setattr(demo, "PARTIAL_EVERY_S", 0.0)
    seen = []

    def before(n):
        seen.append(_partial_count(path) if path.exists() else 0)

    _counting_refine(monkeypatch, fail_at=4, error=RuntimeError, on_call=before)
    with pytest.raises(RuntimeError):
        demo.label(SC, demo.demonstration_seeds(SEED, 3 + 1), partial=path)
    assert seen == [0, 1, 2, 3]
    calls = _counting_refine(monkeypatch)
    fewer = demo.label(SC, demo.demonstration_seeds(SEED, 2), partial=path)
    assert calls[0] == 0  # the first two of the three saved
    _assert_same(fewer, demo.Demonstrations(*(getattr(uninterrupted, f)[:2] for f in FIELDS)))
    resumed = demo.label(SC, demo.demonstration_seeds(SEED, 5), partial=path)
    assert calls[0] == 2
    _assert_same(resumed, uninterrupted)


def test_another_runs_partial_labels_are_ignored(tmp_path, monkeypatch, uninterrupted):
    """Partial labels of another training seed, or of another scenario, are not these: all
    topologies are labelled again (and the file replaced)."""
    for other_seed, scenario in ((SEED + 1, SC), (SEED, SC.replace(sigma_theta_deg=3.0))):
        run = tmp_path / f"run-{other_seed}-{scenario.sigma_theta_deg}"
        _counting_refine(monkeypatch, fail_at=2)
        with pytest.raises(KeyboardInterrupt):
            demo.label(scenario, demo.demonstration_seeds(other_seed, 3), partial=run / demo.PARTIAL_FILE)
        assert _partial_count(run / demo.PARTIAL_FILE) == 1
        calls = _counting_refine(monkeypatch)
        _assert_same(demo.load_or_label(run, SC, SEED, 5, "exact3d"), uninterrupted)
        assert calls[0] == 5


@pytest.mark.parametrize(
    "content",
    [b"not a zip file", "malformed"],
    ids=["garbage", "wrong-shapes"],
)
def test_a_corrupt_partial_file_is_a_value_error_naming_it(tmp_path, content):
    path = tmp_path / demo.PARTIAL_FILE
    if content == "malformed":
        header = json.dumps({"scenario": SC.to_dict(), "geometry": "exact3d"})
        np.savez(
            path,
            header=np.array(header),
            seeds=np.array(demo.demonstration_seeds(SEED, 2), dtype=np.int64),
            counts=np.array([2, 2]),
            sbs=np.zeros((2, SC.m_u, 3)),  # not (k, m_u, 2)
            points=np.zeros((2, 3)),
            outages=np.zeros(2),
        )
    else:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=demo.PARTIAL_FILE):
        demo.load_or_label(tmp_path, SC, SEED, 3, "exact3d")


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_thz_train_full_interrupted_while_labelling_resumes_bit_for_bit(tmp_path, uninterrupted):
    """`thz train --variant full` stopped by SIGINT while it labels: exit 130 with
    "thz: interrupted", the labels done so far on disk; the labelling then continues from
    them and gives the uninterrupted labels."""
    run = tmp_path / "run"
    argv = [
        "train",
        "--variant",
        "full",
        "--seed",
        str(SEED),
        "--demonstrations",
        "5",
        "--n-envs",
        "2",
        "--total-timesteps",
        "16",
        "--learning-starts",
        "4",
        "--batch-size",
        "4",
        "--buffer-size",
        "64",
        "--bc-pretrain-steps",
        "2",
        "--no-progress",
        "--out",
        str(run),
    ]
    code = (
        "import sys; from thzcore.train import demonstrations as d; d.PARTIAL_EVERY_S = 0.0; "
        f"from thzcore.cli import main; sys.exit(main({argv!r}))"
    )
    partial = run / demo.PARTIAL_FILE
    with subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True) as child:
        try:
            deadline = time.monotonic() + 200
            while not partial.exists() and child.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=60)
        finally:
            child.kill()
    assert child.returncode == 130 and err.strip() == "thz: interrupted", err[-2000:]
    done = _partial_count(partial)
    assert 1 <= done < 5 and not (run / demo.DEMO_FILE).exists()
    resumed = demo.load_or_label(run, SC, SEED, 5, "exact3d")
    _assert_same(resumed, uninterrupted)
