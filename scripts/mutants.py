"""Hand-made mutants: each breaks one thing a test claims to guard, and the named tests must fail.

    python scripts/mutants.py [--only NAME ...] [--list]

Every mutant replaces one exact snippet of one file, runs its test command, and puts
the file back (also on Ctrl-C). A mutant of the Rust core that Python tests guard
rebuilds the extension first (``maturin develop --release``, about a minute), and the
clean extension is rebuilt at the end. A mutant whose snippet is no longer in the file
is reported as ``stale`` (the code moved on: update the list). Exit status 1 when a
mutant survives or is stale. ``make mutants`` runs this and cargo-mutants on the core.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
PYTEST = [PY, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts="]


@dataclasses.dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    command: tuple[str, ...]
    """The test run that must fail."""
    rebuild: bool = False
    """The mutant is in the Rust core and the command runs Python tests: rebuild the extension."""


MUTANTS = [
    Mutant(
        "nlos-loss-as-amplitude",
        "rust/channel.rs",
        "10f64.powf(l / 10.0)",
        "10f64.powf(l / 20.0)",
        (*PYTEST, "tests/test_channel.py", "-k", "nlos or numpy_reference"),
        rebuild=True,
    ),
    Mutant(
        "los-probability-offset-sign",
        "rust/channel.rs",
        "(-b * (elevation_deg - a)).exp()",
        "(-b * (elevation_deg + a)).exp()",
        (*PYTEST, "tests/test_channel.py", "-k", "al_hourani"),
        rebuild=True,
    ),
    Mutant(
        "noise-figure-as-amplitude",
        "rust/scenario.rs",
        "10f64.powf(self.noise_figure_db / 10.0)",
        "10f64.powf(self.noise_figure_db / 20.0)",
        ("cargo", "test", "--release", "--quiet", "scenario"),
    ),
    Mutant(
        "fresh-outage-seed-per-call",
        "python/thzcore/envs/_common.py",
        "            seed=self._outage_seed,\n",
        "            seed=int(self.np_random.integers(0, MAX_SEED)),\n",
        (*PYTEST, "tests/test_env_reward.py"),
    ),
    Mutant(
        "qos-not-strict",
        "python/thzcore/outage.py",
        "return bool(np.all(self.per_link < self.p_out_th))",
        "return bool(np.all(self.per_link <= self.p_out_th))",
        (*PYTEST, "tests/test_outage.py"),
    ),
    Mutant(
        "reward-floor-moved",
        "python/thzcore/outage.py",
        "P_FLOOR = 1e-6\n",
        "P_FLOOR = 1e-7\n",
        (*PYTEST, "tests/test_env_reward.py"),
    ),
    Mutant(
        "config-file-beats-explicit-geometry",
        "python/thzcore/cli/training.py",
        "    return base.replace(**config_changes(args))",
        "    changes = config_changes(args)\n"
        "    if changes.get('geometry') == 'exact3d':\n"
        "        changes['geometry'] = base.geometry\n"
        "    return base.replace(**changes)",
        (*PYTEST, "tests/test_cli.py"),
    ),
    Mutant(
        "integer-options-refuse-2.0",
        "python/thzcore/cli/common.py",
        'INT = argtype(parse_int, "int")',
        'INT = argtype(int, "int")',
        (*PYTEST, "tests/test_cli.py"),
    ),
    Mutant(
        "scenario-file-beats-options",
        "python/thzcore/cli/common.py",
        "    return base.replace(**changes) if changes else base",
        "    return base",
        (*PYTEST, "tests/test_cli.py"),
    ),
    Mutant(
        "disconnections-never-reach-their-maximum",
        "python/thzcore/topology.py",
        "rng.integers(0, min(sc.m_d_max, m_s - sc.m_s_min) + 1)",
        "rng.integers(0, max(1, min(sc.m_d_max, m_s - sc.m_s_min)))",
        (*PYTEST, "tests/test_env_topology.py"),
    ),
    Mutant(
        "altitude-rule-clamps",
        "python/thzcore/kinematics.py",
        "        new[2] = old[2]",
        "        new[2] = min(max(new[2], scenario.h_min), scenario.h_max)",
        (*PYTEST, "tests/test_env_kinematics.py"),
    ),
    Mutant(
        "velocity-scaled-by-a_max",
        "python/thzcore/observation.py",
        "obs[3:6] = np.asarray(velocity, dtype=np.float64) / sc.v_max",
        "obs[3:6] = np.asarray(velocity, dtype=np.float64) / sc.a_max",
        (*PYTEST, "tests/test_env_kinematics.py"),
    ),
    Mutant(
        "reward-shift-sign",
        "python/thzcore/train/reward.py",
        "float(reward) + self.shift",
        "float(reward) - self.shift",
        (*PYTEST, "tests/test_train.py", "-k", "shift"),
    ),
    # issue 13 (hardening): memory bounds, Ctrl-C, fork safety, run directories, input errors
    Mutant(
        "per-antenna-lists-before-m_u-is-checked",
        "python/thzcore/scenario.py",
        "        self._checked_counts()\n        kwargs = ",
        "        kwargs = ",
        (*PYTEST, "tests/test_memory_bounds.py", "-k", "huge_m_u"),
    ),
    Mutant(
        "training-networks-not-estimated",
        "python/thzcore/train/algorithm1.py",
        '    check_memory("net_arch", ",".join(map(str, cfg.net_arch)), networks)\n',
        "",
        (*PYTEST, "tests/test_memory_bounds.py", "-k", "huge_networks"),
    ),
    Mutant(
        "fluctuation-draws-not-estimated",
        "rust/outage.rs",
        'memory::check("samples", samples, 16.0 * samples as f64)?;',
        'memory::check("samples", samples, 0.0)?;',
        (*PYTEST, "tests/test_memory_bounds.py", "-k", "fluctuation_draws_beyond"),
        rebuild=True,
    ),
    Mutant(
        "infallible-allocation",
        "rust/memory.rs",
        "v.try_reserve_exact(n).map_err(",
        "Ok::<(), std::collections::TryReserveError>(v.reserve_exact(n)).map_err(",
        (*PYTEST, "tests/test_memory_bounds.py", "-k", "allocation_within"),
        rebuild=True,
    ),
    Mutant(
        "ctrl-c-does-not-cancel-the-work",
        "rust/python/mod.rs",
        "                        cancel.cancel();\n",
        "",
        (*PYTEST, "tests/test_interrupt.py", "-k", "monte_carlo_outage or quadrature_outage"),
        rebuild=True,
    ),
    Mutant(
        "quadrature-rays-cut-far-above-the-links-tolerance",
        "rust/quadrature.rs",
        "    let first = needed.clamp(MIN_FIRST_SCAN, SCAN_BLOCK);\n",
        "    let first = needed.clamp(MIN_FIRST_SCAN, SCAN_BLOCK);\n"
        "    let floor = [floor[0] * 1e3, floor[1] * 1e3];\n",
        ("cargo", "test", "--release", "--quiet", "loose_tolerances_stay_honest"),
    ),
    Mutant(
        "quadrature-round-ignores-ctrl-c",
        "rust/quadrature.rs",
        "            if cancel.is_cancelled() {\n                return (t, Vec::new());",
        "            if false {\n                return (t, Vec::new());",
        (*PYTEST, "tests/test_interrupt.py", "-k", "quadrature"),
        rebuild=True,
    ),
    Mutant(
        "forked-child-reuses-the-parents-pool",
        "rust/pool.rs",
        "        if owner == pid {",
        "        if owner == pid || owner != 0 {",
        (*PYTEST, "tests/test_fork.py", "-k", "fork_pool"),
        rebuild=True,
    ),
    Mutant(
        "allocation-on-the-global-pool",
        "rust/python/mod.rs",
        "    let a = run(py, |_| alloc::allocate(sc, &job, &opts))?;",
        "    let a = py.detach(|| alloc::allocate(sc, &job, &opts)).map_err(to_py)?;",
        (*PYTEST, "tests/test_fork.py", "-k", "allocation"),
        rebuild=True,
    ),
    Mutant(
        "run-dir-arrays-unpickled",
        "python/thzcore/train/checkpoint.py",
        "np.load(fh, allow_pickle=False)",
        "np.load(fh, allow_pickle=True)",
        (*PYTEST, "tests/test_run_dir.py", "-k", "object_array"),
    ),
    Mutant(
        "resume-keeps-episodes-past-the-checkpoint",
        "python/thzcore/train/algorithm1.py",
        "        checkpoint.rewrite_episode_log(run_dir, tr.history)\n",
        "",
        (*PYTEST, "tests/test_run_dir.py", "-k", "episode_log"),
    ),
    Mutant(
        "walls-not-braked-for",
        "python/thzcore/kinematics.py",
        "a = _project_ball_box(accel, scenario.a_max, low, high) if any(braked) else accel",
        "a = accel",
        (*PYTEST, "tests/test_env_kinematics.py", "-k", "full_thrust"),
    ),
    Mutant(
        "resume-ignores-run-options",
        "python/thzcore/cli/training.py",
        "    if named:\n",
        "    if False:\n",
        (*PYTEST, "tests/test_input_errors.py", "-k", "resume_refuses"),
    ),
    Mutant(
        "byte-order-mark-kept",
        "python/thzcore/_files.py",
        'data.decode("utf-8-sig")',
        'data.decode("utf-8")',
        (*PYTEST, "tests/test_input_errors.py", "-k", "bom"),
    ),
    Mutant(
        "scenario-pickled-with-its-core-handle",
        "python/thzcore/scenario.py",
        "        return (_from_fields, (self.to_dict(),))",
        "        return object.__reduce__(self)",
        (*PYTEST, "tests/test_input_errors.py", "-k", "pickles"),
    ),
    Mutant(
        "unreachable-link-is-an-error",
        "rust/channel.rs",
        "noise_los[i].is_nan() || noise_los[i] <= 0.0",
        "!noise_los[i].is_finite() || noise_los[i] <= 0.0",
        (*PYTEST, "tests/test_input_errors.py", "-k", "unreachable"),
        rebuild=True,
    ),
    Mutant(
        "pilot-pool-counts-empty-slots",
        "python/thzcore/pilot.py",
        "        h = h * mask\n",
        "        h = h * 1.0\n",
        (*PYTEST, "tests/test_pilot_numpy.py", "-k", "torch_policy"),
    ),
    Mutant(
        "pilot-waypoint-ignores-altitude",
        "python/thzcore/observation.py",
        "            scenario.h_min + (q[2] + 1.0) * (scenario.h_max - scenario.h_min) / 2.0,",
        "            scenario.h_min + (q[2] + 1.0) * (scenario.h_max - scenario.h_min) / 4.0,",
        (*PYTEST, "tests/test_pilot_flight.py", "-k", "held_waypoint or observes_its_waypoint"),
    ),
    Mutant(
        "tracker-never-brakes",
        "python/thzcore/tracker.py",
        "        speed = min(speed, dist / h)",
        "        speed = scenario.v_max",
        (*PYTEST, "tests/test_pilot_flight.py", "-k", "held_waypoint or turns"),
    ),
    Mutant(
        "mission-judges-the-old-topology",
        "python/thzcore/mission.py",
        '        sel = topo_arr == seg["topology"]',
        '        sel = topo_arr == max(0, seg["topology"] - 1)',
        (*PYTEST, "tests/test_pilot_flight.py", "-k", "same_topology_sequence"),
    ),
    Mutant(
        "trust-ball-not-flown",
        "python/thzcore/train/warm.py",
        "ball.project(predict(observation, deterministic))",
        "predict(observation, deterministic)",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "hovers_inside"),
    ),
    Mutant(
        "trust-ball-proximal-on-the-flown-action",
        "python/thzcore/train/warm.py",
        "self.weight * ((actions - a0) ** 2).sum(dim=1, keepdim=True)",
        "self.weight * ((flown - a0) ** 2).sum(dim=1, keepdim=True)",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "judges_the_flown"),
    ),
    Mutant(
        "trust-ball-blocks-the-gradient",
        "python/thzcore/train/warm.py",
        "return actions + (c + offset * scale - actions).detach()",
        "return c + offset * scale",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "ball_pulls"),
    ),
    Mutant(
        "trust-ball-in-normalised-units",
        "python/thzcore/train/warm.py",
        "metres = (offset * s).norm(dim=1, keepdim=True)",
        "metres = offset.norm(dim=1, keepdim=True)",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "ball_pulls"),
    ),
    Mutant(
        "trust-radius-twice-the-rise",
        "python/thzcore/train/trust_radius.py",
        "limit = f0 * (1.0 + rise)",
        "limit = f0 * (1.0 + 2 * rise)",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "outage_stays"),
    ),
    Mutant(
        "trust-radius-median-direction",
        "python/thzcore/train/trust_radius.py",
        "radius_m=float(below.min()),",
        "radius_m=float(np.median(below)),",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "outage_stays"),
    ),
    Mutant(
        "trust-radius-no-bisection",
        "python/thzcore/train/trust_radius.py",
        "        below[open_[~hit]] = mid[~hit]",
        "        pass",
        (*PYTEST, "tests/test_warm_trust_radius.py", "-k", "outage_stays"),
    ),
]


def build() -> None:
    subprocess.run(["make", "build"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)


def run(m: Mutant) -> str:
    path = ROOT / m.path
    original = path.read_text()
    if original.count(m.old) != 1:
        return "stale"
    try:
        path.write_text(original.replace(m.old, m.new))
        if m.rebuild:
            build()
        proc = subprocess.run(m.command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return "killed" if proc.returncode != 0 else "SURVIVED"
    finally:
        path.write_text(original)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="names of the mutants to run (default: all)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = ap.parse_args()
    chosen = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.list:
        for m in chosen:
            print(f"{m.name:<40} {m.path}")
        return 0
    results = []
    try:
        for m in chosen:
            t0 = time.perf_counter()
            verdict = run(m)
            results.append((m, verdict))
            print(f"{verdict:<9} {m.name:<40} {m.path:<34} {time.perf_counter() - t0:6.1f} s", flush=True)
    finally:
        if any(m.rebuild for m in chosen):
            build()  # the clean extension back in place
    bad = [m.name for m, v in results if v != "killed"]
    tail = f"; not killed: {', '.join(bad)}" if bad else ""
    print(f"{len(results) - len(bad)} of {len(results)} mutants killed{tail}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
