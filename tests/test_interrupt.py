"""Ctrl-C ends every long core call within half a second (issue 13).

Each case starts a call that would run for tens of seconds in a child process,
sends it SIGINT once the call has started, and measures (on the shared monotonic
clock) how long the KeyboardInterrupt took to arrive. The child then makes one
more core call, which must work and agree with a fresh process."""

import json
import signal
import subprocess
import sys
import textwrap
import time

import pytest

LATENCY_S = 0.5
DELAY_S = 1.0

PRELUDE = """
import json, sys, time
import numpy as np
import thzcore
sc = thzcore.Scenario()
sbs = thzcore.random_topology(sc, 6, seed=1)
uav = [75.0, 75.0, 80.0]
def after():
    return thzcore.outage(sc, uav, sbs, samples=5000, seed=3).per_link.tolist()
"""


def interrupt(call: str, timeout: float = 120.0) -> dict:
    """Runs ``call`` in a child, interrupts it DELAY_S after it started; returns the child's report."""
    code = PRELUDE + textwrap.dedent(
        f"""
            print("started", flush=True)
            t0 = time.monotonic()
            try:
                {call}
                report = {{"finished_after_s": time.monotonic() - t0}}
            except KeyboardInterrupt:
                report = {{"interrupted_at": time.monotonic()}}
            report["after"] = after()
            print(json.dumps(report), flush=True)
            """
    )
    with subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    ) as child:
        try:
            assert child.stdout is not None and child.stdout.readline().strip() == "started"
            time.sleep(DELAY_S)
            sent = time.monotonic()
            child.send_signal(signal.SIGINT)
            out, err = child.communicate(timeout=timeout)
        finally:
            child.kill()
    assert child.returncode == 0, err[-3000:]
    report = json.loads(out.strip().splitlines()[-1])
    report["sent_at"] = sent
    return report


def fresh_after() -> list:
    res = subprocess.run(
        [sys.executable, "-c", PRELUDE + "print(json.dumps(after()))"], capture_output=True, text=True, check=True
    )
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def reference():
    return fresh_after()


def assert_interrupted_quickly(report: dict, reference: list) -> None:
    assert "interrupted_at" in report, f"the call finished ({report}) before the signal: make it longer"
    latency = report["interrupted_at"] - report["sent_at"]
    assert latency < LATENCY_S, f"KeyboardInterrupt {latency:.3f} s after SIGINT"
    assert report["after"] == reference  # the core works normally after an interruption


@pytest.mark.slow
def test_monte_carlo_outage_raises_keyboard_interrupt_within_half_a_second(reference):
    report = interrupt("thzcore.outage(sc, uav, sbs, samples=400_000_000, seed=1)")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_quadrature_outage_raises_keyboard_interrupt_within_half_a_second(reference):
    # 200 tight-tolerance quadratures in one call, each up to the level cap
    report = interrupt("thzcore.outage_jobs(sc, [(uav, sbs)] * 200, method='quadrature', rtol=0.0, atol=1e-15)")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_single_quadrature_outage_raises_keyboard_interrupt_within_half_a_second(reference):
    # one refinement at the finest tolerance; several seconds of work in its levels
    report = interrupt("[thzcore.outage(sc, uav, sbs, method='quadrature', rtol=0.0, atol=1e-15) for _ in range(50)]")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_outage_many_raises_keyboard_interrupt_within_half_a_second(reference):
    report = interrupt(
        "thzcore.outage_many(sc, np.tile(uav, (64, 1)) + np.arange(64)[:, None], sbs, samples=10_000_000)"
    )
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_optimum_raises_keyboard_interrupt_within_half_a_second(reference):
    report = interrupt("thzcore.optimum(sc, sbs, search_samples=1_000_000)")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_outage_map_raises_keyboard_interrupt_within_half_a_second(reference):
    report = interrupt("thzcore.outage_map(sc, sbs, z=80.0, nx=31, samples=1_000_000)")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_fluctuation_draws_raise_keyboard_interrupt_within_half_a_second(reference):
    report = interrupt("[thzcore.fluctuation_samples(sc, 30_000_000, 1) for _ in range(200)]")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_allocation_raises_keyboard_interrupt_within_half_a_second(reference):
    # power and size at rtol 0 (the absolute tolerance alone): minutes of quadratures uncancelled
    report = interrupt("thzcore.allocate(sc, uav, sbs, rtol=0.0)")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
def test_allocation_jobs_raise_keyboard_interrupt_within_half_a_second(reference):
    report = interrupt("thzcore.allocate_jobs(sc, [(uav, sbs)] * 4, rtol=0.0)")
    assert_interrupted_quickly(report, reference)


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["outage", "--uav", "75,75,80", "--random", "6", "--seed", "1", "--samples", "400000000"],
        ["optimum", "--random", "6", "--seed", "1", "--samples", "1000000"],
    ],
    ids=["outage", "optimum"],
)
def test_cli_exits_130_within_half_a_second_of_ctrl_c(argv):
    code = f"import sys; from thzcore.cli import main; print('started', flush=True); sys.exit(main({argv!r}))"
    with subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    ) as child:
        try:
            assert child.stdout is not None and child.stdout.readline().strip() == "started"
            time.sleep(DELAY_S + 1.0)  # past the parsing, into the core
            sent = time.monotonic()
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=60)
            elapsed = time.monotonic() - sent
        finally:
            child.kill()
    assert child.returncode == 130 and err.strip() == "thz: interrupted", err[-2000:]
    # includes the interpreter's exit, so a little more than the interrupt itself
    assert elapsed < LATENCY_S + 0.5, elapsed
