#!/usr/bin/env python3
"""The fault matrix: which estimator should a PBVS loop trust under which camera fault?

Runs estimator x fault cell x random start (the cells and estimators of ``--matrix``, default
``scripts/fault_matrix.yaml``) through the ROS-free closed loop
(:func:`crs_pbvs.experiment.closed_loop.run_closed_loop`, the same cores and the same faults as the node
graph), the random starts drawn with the sweep machinery (:func:`crs_pbvs.experiment.sweep.draw_cases`,
the same starts for every cell). Per case: converged (the *true* error within the scenario's tolerances at
the end and from ``time_to_converge`` on), the time to converge (s) and the final true error (m, rad).
Per cell: convergence rate, median time to converge, median and max final error. Writes into ``--out``
(default ``out/fault_matrix``): ``results.csv`` (one row per case, appended as cases finish; a rerun with
the same ``--out`` runs only the cases missing from it), ``table.md`` and ``fault_matrix.png``.

    .venv/bin/python scripts/fault_matrix.py [--matrix FILE] [--out DIR] [--jobs N] [--starts N]
        [--estimators a,b] [--cells a,b] [--duration S]
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from crs_pbvs.experiment.closed_loop import run_closed_loop
from crs_pbvs.experiment.scenario import Scenario, load_scenario
from crs_pbvs.experiment.sweep import draw_cases
from crs_pose_estimation import ESTIMATOR_NAMES
from crs_vision_sim.faults import Faults

DEFAULT_MATRIX = Path(__file__).with_name("fault_matrix.yaml")
MATRIX_KEYS = ("base", "estimators", "starts", "spread", "seed", "cells")


@dataclass(frozen=True)
class Case:
    estimator: str
    cell: str
    start: int
    scenario: Scenario


def load_matrix(path: Path) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    unknown = sorted(set(data) - set(MATRIX_KEYS))
    if unknown:
        raise SystemExit(f"{path}: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(MATRIX_KEYS)}")
    bad = [e for e in data.get("estimators", []) if e not in ESTIMATOR_NAMES]
    if bad:
        raise SystemExit(f"{path}: estimators: expected names from {', '.join(ESTIMATOR_NAMES)}, got {bad}")
    for name, faults in (data.get("cells") or {}).items():
        Faults.from_dict(faults or {})  # a bad fault name or value fails here, naming it
        if not isinstance(name, str):
            raise SystemExit(f"{path}: cells: expected names, got {name!r}")
    return data


def build_cases(matrix: dict[str, Any]) -> list[Case]:
    base = load_scenario().replace(**(matrix.get("base") or {}))
    starts = draw_cases(base, int(matrix.get("starts", 4)), seed=int(matrix.get("seed", 0)),
                        spread=float(matrix.get("spread", 0.25)))  # fmt: skip
    cases = []
    for estimator in matrix["estimators"]:
        for cell, faults in matrix["cells"].items():
            for i, start in enumerate(starts):
                s = start.scenario.replace(estimator=estimator, faults=Faults.from_dict(faults or {}).to_dict())
                cases.append(Case(estimator, cell, i, s))
    return cases


def run_case(case: Case) -> dict[str, Any]:
    t0 = time.perf_counter()
    r = run_closed_loop(case.scenario).result
    converged = r.true_time_to_converge is not None
    return {
        "estimator": case.estimator,
        "cell": case.cell,
        "start": case.start,
        "seed": case.scenario.seed,
        "converged": converged,
        "time_to_converge_s": r.true_time_to_converge if converged else math.nan,
        "final_translation_error_m": r.final_translation_error,
        "final_rotation_error_rad": r.final_rotation_error,
        "estimation_failures": r.estimation_failures,
        "dropped_frames": r.dropped_frames,
        "outlier_points": r.outlier_points,
        "wall_s": time.perf_counter() - t0,
        **{f"faults.{k}": v for k, v in case.scenario.faults.to_dict().items() if k != "hand_eye_error"},
    }


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a results.csv written by this script (typed back), [] when there is none."""
    if not path.exists():
        return []
    out = []
    with path.open(newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = dict(r)
            row["converged"] = r["converged"] == "True"
            for key in ("time_to_converge_s", "final_translation_error_m", "final_rotation_error_rad", "wall_s"):
                row[key] = float(r[key])
            out.append(row)
    return out


def summarise(rows: list[dict[str, Any]], estimators: list[str], cells: list[str]) -> list[dict[str, Any]]:
    out = []
    for cell in cells:
        for est in estimators:
            group = [r for r in rows if r["cell"] == cell and r["estimator"] == est]
            if not group:
                continue
            conv = [r for r in group if r["converged"]]
            et = np.array([r["final_translation_error_m"] for r in group])
            er = np.array([r["final_rotation_error_rad"] for r in group])
            out.append({
                "cell": cell,
                "estimator": est,
                "runs": len(group),
                "convergence_rate": len(conv) / len(group),
                "median_time_to_converge_s": (
                    float(np.median([r["time_to_converge_s"] for r in conv])) if conv else math.nan
                ),
                "median_final_translation_error_m": float(np.median(et)),
                "max_final_translation_error_m": float(et.max()),
                "median_final_rotation_error_rad": float(np.median(er)),
                "max_final_rotation_error_rad": float(er.max()),
            })  # fmt: skip
    return out


def table(summary: list[dict[str, Any]], matrix: dict[str, Any], wall: float, n: int) -> str:
    base = matrix.get("base") or {}
    lines = [
        "### Fault matrix (scripts/fault_matrix.py, ROS-free closed loop)",
        "",
        f"{n} runs: base {base}, {matrix.get('starts')} random starts per cell (the same for every cell), "
        f"seed {matrix.get('seed', 0)}; {wall:.0f} s wall for the cases run this time. Converged: the true error "
        "within 0.5 mm and 0.5 deg at the end of the run and from the time to converge on.",
        "",
        "| fault cell | estimator | converged | median time to converge (s) | final error median / max (mm) "
        "| final error median / max (deg) |",
        "|---|---|---|---|---|---|",
    ]
    for s in summary:
        ttc = s["median_time_to_converge_s"]
        lines.append(
            f"| {s['cell']} | {s['estimator']} | {s['convergence_rate'] * 100:.0f} % ({s['runs']}) | "
            f"{'-' if math.isnan(ttc) else f'{ttc:.2f}'} | "
            f"{s['median_final_translation_error_m'] * 1e3:.3f} / {s['max_final_translation_error_m'] * 1e3:.3f} | "
            f"{math.degrees(s['median_final_rotation_error_rad']):.3f} / "
            f"{math.degrees(s['max_final_rotation_error_rad']):.3f} |"
        )
    return "\n".join(lines) + "\n"


def figure(summary: list[dict[str, Any]], estimators: list[str], cells: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def grid(key: str) -> np.ndarray:
        g = np.full((len(estimators), len(cells)), np.nan)
        for s in summary:
            g[estimators.index(s["estimator"]), cells.index(s["cell"])] = s[key]
        return g

    panels = [
        ("convergence_rate", "convergence rate", 1.0, "{:.0%}"),
        ("median_time_to_converge_s", "median time to converge (s)", 1.0, "{:.1f}"),
        ("median_final_translation_error_m", "median final error (mm)", 1e3, "{:.2g}"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(16, 0.6 * len(estimators) + 2.5), constrained_layout=True)
    for ax, (key, title, scale, fmt) in zip(axes, panels, strict=True):
        g = grid(key) * scale
        shown = np.log10(np.maximum(g, 1e-6)) if key.startswith("median_final") else g
        im = ax.imshow(shown, cmap="viridis_r" if key != "convergence_rate" else "viridis", aspect="auto")
        ax.set_xticks(range(len(cells)), cells, rotation=30, ha="right")
        ax.set_yticks(range(len(estimators)), estimators)
        ax.set_title(title + (" (log colour)" if key.startswith("median_final") else ""))
        for i in range(len(estimators)):
            for j in range(len(cells)):
                if np.isfinite(g[i, j]):
                    ax.text(j, i, fmt.format(g[i, j]), ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle("Fault matrix: estimator x camera fault (1 px noise; random starts)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--matrix", type=Path, default=DEFAULT_MATRIX, help="matrix YAML (default: %(default)s)")
    ap.add_argument("--out", type=Path, default=Path("out/fault_matrix"))
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2: the machine is shared)")
    ap.add_argument("--starts", type=int, help="override the matrix's number of random starts")
    ap.add_argument("--estimators", help="comma-separated subset of the matrix's estimators")
    ap.add_argument("--cells", help="comma-separated subset of the matrix's cells")
    ap.add_argument("--duration", type=float, help="override the base scenario's duration, s")
    args = ap.parse_args(argv)
    matrix = load_matrix(args.matrix)
    if args.starts is not None:
        matrix["starts"] = args.starts
    if args.duration is not None:
        matrix["base"] = {**(matrix.get("base") or {}), "duration": args.duration}
    for key, opt in (("estimators", args.estimators), ("cells", args.cells)):
        if opt:
            wanted = opt.split(",")
            have = list(matrix[key])
            missing = [w for w in wanted if w not in have]
            if missing:
                raise SystemExit(f"--{key}: expected names from {', '.join(have)}, got {missing}")
            matrix[key] = wanted if key == "estimators" else {w: matrix[key][w] for w in wanted}
    cases = build_cases(matrix)
    estimators, cells = list(matrix["estimators"]), list(matrix["cells"])
    print(f"fault matrix: {len(estimators)} estimators x {len(cells)} cells x {matrix['starts']} starts = "
          f"{len(cases)} runs on {args.jobs} worker(s)", flush=True)  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path = args.out / "results.csv"
    done = read_rows(csv_path)
    have = {(r["estimator"], r["cell"], int(r["start"]), int(r["seed"])) for r in done}
    todo = [c for c in cases if (c.estimator, c.cell, c.start, c.scenario.seed) not in have]
    if done:
        print(f"{len(cases) - len(todo)} case(s) already in {csv_path}; running the {len(todo)} missing", flush=True)
    t0 = time.perf_counter()
    if todo:
        ctx = multiprocessing.get_context("spawn")
        jobs = max(1, min(args.jobs, len(todo)))
        with ctx.Pool(jobs) as pool, csv_path.open("a", newline="", encoding="utf-8") as fh:
            writer: Any = None
            for k, row in enumerate(pool.imap_unordered(run_case, todo), start=1):
                if writer is None:
                    writer = csv.DictWriter(fh, fieldnames=list(row))
                    if fh.tell() == 0:
                        writer.writeheader()
                writer.writerow(row)
                fh.flush()
                print(f"[{k}/{len(todo)}] {row['cell']} {row['estimator']} start {row['start']}: "
                      f"{'converged' if row['converged'] else 'NOT converged'}, "
                      f"{row['final_translation_error_m'] * 1e3:.3f} mm, {row['wall_s']:.1f} s",
                      flush=True)  # fmt: skip
    wall = time.perf_counter() - t0
    wanted = {(c.estimator, c.cell, c.start, c.scenario.seed) for c in cases}
    rows = [r for r in read_rows(csv_path) if (r["estimator"], r["cell"], int(r["start"]), int(r["seed"])) in wanted]
    summary = summarise(rows, estimators, cells)
    text = table(summary, matrix, wall, len(rows))
    (args.out / "table.md").write_text(text, encoding="utf-8")
    figure(summary, estimators, cells, args.out / "fault_matrix.png")
    print(text)
    print(f"wrote {args.out / 'results.csv'}, {args.out / 'table.md'}, {args.out / 'fault_matrix.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
