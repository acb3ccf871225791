"""The generalising pilot's results, one command:

    python scripts/pilot_results.py [--pilot default] [--out runs/pilot-results]
        [--topologies 50] [--dynamic-seeds 11-20] [--changes 3] [--skip-algorithm1]
        [--stages held_out,reproduction,dynamic]

1. **Held-out hover** (``thzcore.evaluation``): the pilot on 50 held-out topologies from
   the area centre at rest, zero-shot and with the local refinement, against
   ``thzcore.optimum`` (quadrature) on the same topology; settle time against the
   minimum-time bound; decision time. The refinement alone (from the start point, no
   pilot) says what the pilot adds to it.
2. **The 5 reproduction topologies** (seeds 1-5, as ``scripts/reproduce_paper.py``):
   zero-shot pilot, pilot + refinement, Algorithm 1 fresh (the paper setting), Algorithm 1
   warm-started from the pilot (``thz train --init``), the two baselines and the oracle
   pilot, the refinement alone, every hover point judged by the same quadrature.
3. **Dynamic flight** (``thzcore.mission``): every pilot through the same 3 changes of
   each of 10 seeds; time-averaged network max-outage; the paper's Fig. 4 in the dynamic
   setting.

Each stage writes its own JSON into ``--out`` (``held_out.json``, ``reproduction.json``,
``dynamic.json``) as it finishes; ``--stages`` picks the stages to compute (the others are
read back from ``--out`` when present), so the stages can run one after another or be
redone alone. Then ``pilot_results.json``, ``pilot_results.md`` and ``fig4_dynamic.png``
are written from whatever stages exist, and copied to ``docs/results/`` and
``docs/figures/`` (``--no-docs`` to skip). The oracle is cached in ``--out/oracle.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

import thzcore
from thzcore import evaluation, mission, pilot, plots
from thzcore.outage import outage
from thzcore.refine import refine, refine_pilot
from thzcore.train.config import TD3Config

ROOT = Path(__file__).resolve().parents[1]


def _q(values) -> dict:
    a = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(a)),
        "p90": float(np.quantile(a, 0.9)),
        "mean": float(a.mean()),
        "max": float(a.max()),
    }


def _hover(sc: thzcore.Scenario, point, sbs) -> float:
    return outage(sc, np.asarray(point, dtype=float), sbs, method="quadrature").max


def held_out(sc, pil, oracle, n: int, save) -> dict:
    rows = []
    alone: list[float] = []  # the refinement without the pilot, from the start point: what the pilot adds to it
    actor: list[float] = []  # a pilot with a hover value: its actor's own waypoint, what the value adds to it
    bare = None if pil.value is None else dataclasses.replace(pil, value=None)

    def value(complete: bool) -> dict:
        summary = evaluation.summary(rows)
        summary["refinement_alone_over_oracle"] = {k: v for k, v in _q(alone).items() if k != "mean"}
        if actor:
            summary["actor_alone_over_oracle"] = {k: v for k, v in _q(actor).items() if k != "mean"}
        out = [{**r.to_dict(), "refinement_alone_ratio": a} for r, a in zip(rows, alone, strict=True)]
        return {"summary": summary, "rows": out, "complete": complete}

    for seed in evaluation.HELD_OUT_SEEDS[:n]:
        rows += evaluation.judge(pil, sc, [seed], oracle, with_refinement=True)
        r = rows[-1]
        sbs = evaluation.topology(sc, seed)
        alone.append(refine(sc, sbs, evaluation.start_point(sc), geometry=pil.geometry).outage / r.oracle_outage)
        if bare is not None:
            actor.append(evaluation.judge(bare, sc, [seed], oracle, with_refinement=False)[0].ratio)
        print(
            f"held-out topology {seed}: hover/oracle {r.ratio:.4f}, refined {r.refined_ratio:.4f}, "
            f"refinement alone {alone[-1]:.4f}",
            flush=True,
        )
        save(value(False))
    return value(True)


def reproduction(sc, pil, source: str, oracle, out: Path, with_algorithm1: bool) -> list[dict]:
    from thzcore.train.paper_run import run_paper
    from thzcore.train.warm import run_warm

    cfg = TD3Config()
    rows = []
    start = evaluation.start_point(sc)
    saved = out / "reproduction.json"
    previous = {r["seed"]: r for r in json.loads(saved.read_text())["rows"]} if saved.exists() else {}
    for k in range(1, 6):
        sbs = evaluation.topology(sc, k)
        orc = oracle.get(k, sbs)
        f = pilot.fly(pil, sc, sbs, start=start, duration_s=evaluation.FLIGHT_S)
        ref = refine_pilot(pil, sc, sbs, start)  # as it flies: the refined first waypoint
        row = {
            "seed": k,
            "n_sbs": len(sbs),
            "oracle": orc["max"],
            "pilot": f.hover_outage,
            "pilot_refined": ref.outage,
            "refinement_alone": refine(sc, sbs, start, geometry=pil.geometry).outage,
            "centroid_best_z": orc["baselines"]["centroid_best_z"]["max"],
            "centroid_z60": orc["baselines"]["centroid_z60"]["max"],
            "oracle_pilot": orc["max"],
        }
        if with_algorithm1:
            # Algorithm 1 fresh does not depend on the pilot: a finished run of the same
            # config on the same topology is read back, with the time it took then.
            t0 = time.perf_counter()
            fresh = _finished(out / f"algorithm1-{k}", k, sbs, cfg)
            fresh_s = (previous.get(k) or {}).get("algorithm1_s") if fresh is not None else None
            if fresh is None or fresh_s is None:
                fresh = run_paper(sc, sbs, cfg, seed=k, run_dir=out / f"algorithm1-{k}", start=start, progress=False)
                fresh_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            warm = run_warm(sc, sbs, cfg, source, seed=k, run_dir=out / f"warm-{k}", start=start, progress=False)
            t2 = time.perf_counter()
            row.update(
                algorithm1=_hover(sc, fresh["hover_point"], sbs),
                algorithm1_convergence=fresh["convergence_episode"],
                algorithm1_s=fresh_s,
                warm=_hover(sc, warm["hover_point"], sbs),
                warm_convergence=warm["convergence_episode"],
                warm_s=t2 - t1,
                warm_trust=warm["trust"],
                warm_anchor=warm["anchor"],
                warm_anchor_point=warm["anchor_point"],
                warm_hover_point=warm["hover_point"],
                warm_trust_rise=warm["trust_rise"],
                warm_trust_radius_m=warm["trust_radius_m"],
            )
        rows.append(row)
        print(
            f"reproduction topology {k}: " + ", ".join(f"{a} {b:.4g}" for a, b in row.items() if isinstance(b, float)),
            flush=True,
        )
    return rows


def _finished(run_dir: Path, seed: int, sbs, cfg: TD3Config) -> dict | None:
    """The result of a finished Algorithm 1 run in ``run_dir`` with this seed, topology and config, else None."""
    path = run_dir / "result.json"
    if not path.exists():
        return None
    r = json.loads(path.read_text())
    same = r.get("seed") == seed and r.get("cfg") == cfg.to_dict() and np.array_equal(np.asarray(r["sbs"]), sbs)
    return r if same else None


def dynamic(sc, pil, seeds, changes: int, with_algorithm1: bool, out: Path, save) -> dict:
    flights: dict[str, list] = {}

    def controllers():
        yield mission.PilotController(pil)
        yield mission.PilotController(pil, refine_hover=True)
        yield mission.PointController("oracle pilot", mission.oracle_point(sc), sc)
        yield mission.PointController("refinement alone", mission.refined_point(sc, pil.geometry), sc)
        yield mission.PointController("centroid best z", mission.centroid_point(sc), sc)
        yield mission.PointController("centroid 60 m", mission.centroid_point(sc, 60.0), sc)
        if with_algorithm1:
            from thzcore.train.dynamic import Algorithm1Controller

            yield Algorithm1Controller(sc, TD3Config(), seed, out / f"fly-{seed}", progress=False)

    for seed in seeds:
        for c in controllers():
            t0 = time.perf_counter()
            f = mission.fly_mission(c, sc, seed=seed, changes=changes)
            flights.setdefault(c.name, []).append(
                {
                    "seed": seed,
                    "mean_outage": f.mean_outage,
                    "times": f.times.tolist(),
                    "outage": f.outage.tolist(),
                    "change_times": [s["t_start_s"] for s in f.segments[1:]],
                    "segments": [{k: v for k, v in s.items() if k != "sbs"} for s in f.segments],
                    "wall_s": time.perf_counter() - t0,
                }
            )
        print(
            f"dynamic seed {seed}: " + ", ".join(f"{n} {v[-1]['mean_outage']:.4f}" for n, v in flights.items()),
            flush=True,
        )
        done = [f["seed"] for f in flights["oracle pilot"]]
        save({**_dynamic_summary(flights, changes), "complete": done == list(seeds)})
    return {**_dynamic_summary(flights, changes), "complete": True}


def _dynamic_summary(flights: dict[str, list], changes: int) -> dict:
    oracle_means = np.array([f["mean_outage"] for f in flights["oracle pilot"]])
    summary = {}
    for name, fl in flights.items():
        means = np.array([f["mean_outage"] for f in fl])
        summary[name] = {
            "mean_outage": float(means.mean()),
            "over_oracle_pilot": _q(means / oracle_means),
            "per_seed": means.tolist(),
        }
    seeds = [f["seed"] for f in flights["oracle pilot"]]
    return {"seeds": seeds, "changes": changes, "summary": summary, "flights": flights}


def markdown(res: dict) -> str:
    lines: list[str] = []
    if "held_out" in res:
        lines += _held_out_markdown(res["held_out"]["summary"])
        if not res["held_out"].get("complete", True):
            lines += ["", "(The run was stopped after these topologies.)"]
    if "reproduction" in res:
        lines += _reproduction_markdown(res["reproduction"])
    if "dynamic" in res:
        lines += _dynamic_markdown(res["dynamic"])
        if not res["dynamic"].get("complete", True):
            lines += ["", "(The run was stopped after these seeds.)"]
    return "\n".join(lines) + "\n"


def _held_out_markdown(h: dict) -> list[str]:
    lines = [
        f"Held-out topologies: {h['topologies']} (seeds {evaluation.HELD_OUT_FIRST_SEED}-"
        f"{evaluation.HELD_OUT_FIRST_SEED + h['topologies'] - 1}), from the area centre at rest, hover after "
        f"{evaluation.FLIGHT_S:.0f} s, against `thzcore.optimum` (quadrature).",
        "",
        "| | median | 90th percentile | max |",
        "|---|---|---|---|",
    ]
    for key, label in (
        ("hover_over_oracle", "pilot hover / oracle (zero-shot)"),
        ("actor_alone_over_oracle", "its actor alone (no hover value) / oracle"),
        ("refined_over_oracle", "pilot + refinement / oracle"),
        ("refinement_alone_over_oracle", "refinement alone (from the start, no pilot) / oracle"),
        ("centroid_best_z_over_oracle", "centroid at best altitude / oracle"),
        ("centroid_z60_over_oracle", "centroid at 60 m / oracle"),
        ("settle_over_bound", "settle time / minimum-time bound"),
        ("refined_settle_over_bound", "settle time with refinement / its bound"),
        ("decision_ms", "decision (pilot.act), ms: median of each flight"),
        ("decision_max_ms", "slowest decision (pilot.act) of each flight, ms"),
        ("refine_s", "refinement, s"),
    ):
        if key in h:
            lines.append(f"| {label} | {h[key]['median']:.3f} | {h[key]['p90']:.3f} | {h[key]['max']:.3f} |")
    return lines


def _reproduction_markdown(rows: list[dict]) -> list[str]:
    lines = ["", "Reproduction topologies (seeds 1-5): network outage at the hover point (quadrature), / oracle.", ""]
    cols = [
        ("pilot", "pilot"),
        ("pilot_refined", "pilot + refinement"),
        ("refinement_alone", "refinement alone"),
        ("algorithm1", "Algorithm 1 fresh"),
        ("warm", "Algorithm 1 warm"),
        ("centroid_best_z", "centroid best z"),
        ("centroid_z60", "centroid 60 m"),
        ("oracle_pilot", "oracle pilot"),
    ]
    cols = [c for c in cols if c[0] in rows[0]]
    ball = rows[0].get("warm_trust_radius_m") is not None  # the warm start's hard trust region
    lines.append(
        "| topology | SBSs | oracle | "
        + " | ".join(c[1] for c in cols)
        + " | converged fresh / warm (episode) |"
        + (" warm: trust radius / hover to anchor (m) |" if ball else "")
    )
    lines.append("|---" * (len(cols) + 4 + ball) + "|")
    for r in rows:
        conv = f"{r.get('algorithm1_convergence', '-')} / {r.get('warm_convergence', '-')}"
        off = ""
        if ball:
            d = float(np.linalg.norm(np.subtract(r["warm_hover_point"], r["warm_anchor_point"])))
            off = f" {r['warm_trust_radius_m']:.2f} / {d:.2f} |"
        lines.append(
            f"| {r['seed']} | {r['n_sbs']} | {r['oracle']:.4f} | "
            + " | ".join(f"{r[c] / r['oracle']:.3f}" for c, _ in cols)
            + f" | {conv} |{off}"
        )
    lines.append(
        "| median | | | "
        + " | ".join(f"{np.median([r[c] / r['oracle'] for r in rows]):.3f}" for c, _ in cols)
        + " | |"
        + (" |" if ball else "")
    )
    return lines


def _dynamic_markdown(dyn: dict) -> list[str]:
    d = dyn["summary"]
    lines = [
        "",
        f"Dynamic flight: seeds {dyn['seeds'][0]}-{dyn['seeds'][-1]}, "
        f"{dyn['changes']} topologies each, time-averaged network max-outage (quadrature at every 1 s instant).",
        "",
        "| pilot | mean outage | / oracle pilot: median | mean | max |",
        "|---|---|---|---|---|",
    ]
    for name, s in d.items():
        r = s["over_oracle_pilot"]
        lines.append(f"| {name} | {s['mean_outage']:.4f} | {r['median']:.3f} | {r['mean']:.3f} | {r['max']:.3f} |")
    return lines


STAGES = ("held_out", "reproduction", "dynamic")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pilot", default="default")
    ap.add_argument("--out", default="runs/pilot-results")
    ap.add_argument("--topologies", type=int, default=evaluation.HELD_OUT_COUNT)
    ap.add_argument("--dynamic-seeds", default="11-20")
    ap.add_argument("--changes", type=int, default=3)
    ap.add_argument("--skip-algorithm1", action="store_true", help="leave out Algorithm 1 (the slow part)")
    ap.add_argument(
        "--stages", default=",".join(STAGES), help="comma-separated stages to compute: " + ", ".join(STAGES)
    )
    ap.add_argument("--no-docs", action="store_true")
    args = ap.parse_args()
    stages = [v.strip() for v in args.stages.split(",") if v.strip()]
    if unknown := sorted(set(stages) - set(STAGES)):
        ap.error(f"--stages: unknown {unknown}, allowed {list(STAGES)}")
    lo, hi = (int(v) for v in args.dynamic_seeds.split("-"))
    seeds = list(range(lo, hi + 1))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = thzcore.Scenario()
    pil = pilot.load(args.pilot)
    oracle = evaluation.OracleCache(sc, out / "oracle.json", pil.geometry)
    for stage in stages:
        t0, c0 = time.perf_counter(), time.process_time()
        load0 = os.getloadavg()

        def save(value: dict, stage: str = stage, t0: float = t0, c0: float = c0, load0: Any = load0) -> None:
            # Written after every topology or seed, so a stopped run keeps what it measured
            # ("complete": false says it was stopped).
            value.update(
                pilot=args.pilot,
                wall_s=time.perf_counter() - t0,
                cpu_s=time.process_time() - c0,
                load_average_start=load0,
                load_average_end=os.getloadavg(),
            )
            tmp = out / f"tmp-{stage}.json"
            tmp.write_text(json.dumps(value, indent=1))
            tmp.replace(out / f"{stage}.json")

        if stage == "held_out":
            value: Any = held_out(sc, pil, oracle, args.topologies, save)
            print(json.dumps(value["summary"], indent=1), flush=True)
        elif stage == "reproduction":
            value = {"rows": reproduction(sc, pil, args.pilot, oracle, out, not args.skip_algorithm1), "complete": True}
        else:
            value = dynamic(sc, pil, seeds, args.changes, not args.skip_algorithm1, out, save)
        save(value)
    res: dict[str, Any] = {
        "pilot": args.pilot,
        "pilot_meta": {k: v for k, v in pil.meta.items() if k in ("training", "command")},
    }
    for stage in STAGES:
        path = out / f"{stage}.json"
        if path.exists():
            res[stage] = json.loads(path.read_text())
    if "reproduction" in res:
        res["reproduction"] = res["reproduction"]["rows"]
    (out / "pilot_results.json").write_text(json.dumps(res, indent=1))
    md = markdown(res)
    (out / "pilot_results.md").write_text(md)
    if "dynamic" in res:
        panels = []
        dyn = res["dynamic"]
        for seed in dyn["seeds"][:3]:
            flights = []
            change_times: list = []
            for name, fl in dyn["flights"].items():
                f = next(x for x in fl if x["seed"] == seed)
                flights.append({"name": name, "times": f["times"], "outage": f["outage"]})
                change_times = f["change_times"]
            panels.append({"seed": seed, "flights": flights, "change_times": change_times})
        plots.plot_dynamic_flights(
            panels,
            out / "fig4_dynamic.png",
            title="network max outage across topology changes, every pilot on the same seeds",
        )
    print(md)
    if not args.no_docs:
        shutil.copy(out / "pilot_results.md", ROOT / "docs" / "results" / "pilot_results.md")
        shutil.copy(out / "pilot_results.json", ROOT / "docs" / "results" / "pilot_results.json")
        if "dynamic" in res:
            shutil.copy(out / "fig4_dynamic.png", ROOT / "docs" / "figures" / "fig4_dynamic.png")


if __name__ == "__main__":
    main()
