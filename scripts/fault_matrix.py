#!/usr/bin/env python3
"""The fault matrix: which estimator should a PBVS loop trust under which camera fault?

The matrix is the sweep files of ``--matrix`` (default ``sweeps/fault_matrix/``: one file per fault kind,
``crs-pbvs sweep`` format: estimator x fault level x random starts, the same starts in every file). Their
cases (built by :func:`crs_pbvs.experiment.sweep_grid.build_cases`, exactly the cases ``crs-pbvs sweep``
runs) are run here on the ROS-free closed loop (:func:`crs_pbvs.experiment.closed_loop.run_closed_loop`,
the same cores and faults as the node graph, several times faster), or with ``--cli`` through
``crs-pbvs sweep FILE --out DIR/<file>`` on the in-process graph (then tabulated from its
``results.parquet``). Per case: converged (the *true* error within the scenario's tolerances at the end of
the run and from ``time_to_converge`` on), the time to converge (s) and the final true error (m, rad). Per
cell: convergence rate, median time to converge, median and max final error. Writes into ``--out`` (default
``out/fault_matrix``): ``results.csv`` (one row per case, appended as cases finish; a rerun with the same
``--out`` runs only the missing cases), ``table.md`` and ``fault_matrix.png``.

    .venv/bin/python scripts/fault_matrix.py [--matrix DIR] [--out DIR] [--jobs N] [--starts N]
        [--cell-starts CELL=N,...] [--estimators a,b] [--cells a,b] [--duration S] [--cli]

``--cells`` also sets the order the cells run in (a priority when time is short); the table keeps
:data:`CELL_ORDER`. Beside each convergence rate: the one-sided 95 % lower confidence bound (Clopper-Pearson).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import multiprocessing
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crs_pbvs.experiment.closed_loop import run_closed_loop
from crs_pbvs.experiment.scenario import Scenario
from crs_pbvs.experiment.sweep_grid import SweepSpec, load_sweep
from crs_pbvs.experiment.sweep_grid import build_cases as build_sweep_cases

#: crs-pbvs sweep's exit code when stopped by Ctrl-C or SIGTERM, every finished case on disk.
INTERRUPTED = 130
DEFAULT_MATRIX = Path(__file__).resolve().parents[1] / "sweeps" / "fault_matrix"


@dataclass(frozen=True)
class Case:
    estimator: str
    cell: str
    start: int
    scenario: Scenario


#: The order of the cells in the table and figure (other files follow, by name).
CELL_ORDER = ("none", "outliers", "drops", "latency", "occlusion", "focal", "principal_point", "hand_eye")


def _files(matrix: Path) -> list[Path]:
    if not matrix.is_dir():
        return [matrix]
    files = sorted(matrix.glob("*.yaml"))
    return sorted(files, key=lambda f: CELL_ORDER.index(f.stem) if f.stem in CELL_ORDER else len(CELL_ORDER))


def _level(value: Any) -> str:
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ",".join(f"{float(v):g}" for v in value) + "]"
    return f"{float(value):g}"


def _cell_name(stem: str, values: dict[str, Any]) -> str:
    levels = [_level(v) for k, v in values.items() if k.startswith("faults.") and stem != "none"]
    return " ".join([stem, *levels])


def clopper_pearson_lower(successes: int, n: int, confidence: float = 0.95) -> float:
    """The one-sided ``confidence`` lower bound of a binomial rate from ``successes`` of ``n`` (exact,
    Clopper-Pearson: the p at which P(X >= successes | p) = 1 - confidence); 0 when there is no success."""
    from scipy.stats import beta

    if n <= 0 or not 0 <= successes <= n:
        raise ValueError(f"clopper_pearson_lower: expected 0 <= successes <= n, n > 0, got {successes} of {n}")
    return 0.0 if successes == 0 else float(beta.ppf(1.0 - confidence, successes, n - successes + 1))


def build_cases(matrix: Path, *, starts: int | None = None, duration: float | None = None,
                estimators: list[str] | None = None, cells: list[str] | None = None,
                cell_starts: dict[str, int] | None = None) -> list[Case]:
    """The cases of every sweep file in ``matrix`` (a folder of sweep YAMLs, or one file), filtered."""
    files = _files(matrix)
    if not files:
        raise SystemExit(f"--matrix: expected sweep YAML files in {matrix}, found none")
    out = []
    for path in files:
        spec = load_sweep(path)
        n = (cell_starts or {}).get(path.stem, starts)
        if n is not None:
            spec = dataclasses.replace(spec, starts=n)
        if duration is not None:
            spec = dataclasses.replace(spec, scenario={**spec.scenario, "duration": duration})
        for c in build_sweep_cases(spec, source=str(path)):
            name = _cell_name(path.stem, c.values)
            if (estimators and c.scenario.estimator not in estimators) or (cells and path.stem not in cells):
                continue
            out.append(Case(c.scenario.estimator, name, int(c.values.get("start", 0)), c.scenario))
    return out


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
                "converged": len(conv),
                "convergence_rate": len(conv) / len(group),
                "convergence_lower_95": clopper_pearson_lower(len(conv), len(group)),
                "failures": ", ".join(
                    f"{k}: {v}" for k, v in sorted(Counter(str(r.get("failure") or "did not converge")
                                                           for r in group if not r["converged"]).items())
                ),
                "median_time_to_converge_s": (
                    float(np.median([r["time_to_converge_s"] for r in conv])) if conv else math.nan
                ),
                "median_final_translation_error_m": float(np.median(et)),
                "max_final_translation_error_m": float(et.max()),
                "median_final_rotation_error_rad": float(np.median(er)),
                "max_final_rotation_error_rad": float(er.max()),
            })  # fmt: skip
    return out


def _starts_text(cases: list[Case]) -> str:
    per_cell: dict[str, int] = {}
    for c in cases:
        per_cell[c.cell] = max(per_cell.get(c.cell, 0), c.start + 1)
    counts = sorted(set(per_cell.values()))
    return "/".join(str(n) for n in counts)


def table(summary: list[dict[str, Any]], runner: str, wall: float, n: int, cases: list[Case]) -> str:
    base = cases[0].scenario
    setting = (
        f"gain {base.gain:g}/s, {base.duration:g} s runs, {base.pixel_noise:g} px noise, "
        f"{_starts_text(cases)} random starts per cell (the same start poses in every cell, from the first)"
    )
    lines = [
        f"### Fault matrix (scripts/fault_matrix.py, {runner})",
        "",
        f"{n} runs: {setting}; {wall:.0f} s wall for the cases run this time. Converged: the true error within "
        "0.5 mm and 0.5 deg at the end of the run and from the time to converge on. In brackets: the one-sided 95 % "
        "lower confidence bound of the convergence rate (exact, Clopper-Pearson).",
        "",
        "| fault cell | estimator | converged (95 % lower bound) | median time to converge (s) "
        "| final error median / max (mm) | final error median / max (deg) | why not converged |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        ttc = s["median_time_to_converge_s"]
        lines.append(
            f"| {s['cell']} | {s['estimator']} | {s['converged']}/{s['runs']} "
            f"({s['convergence_lower_95'] * 100:.0f} %) | "
            f"{'-' if math.isnan(ttc) else f'{ttc:.2f}'} | "
            f"{s['median_final_translation_error_m'] * 1e3:.3f} / {s['max_final_translation_error_m'] * 1e3:.3f} | "
            f"{math.degrees(s['median_final_rotation_error_rad']):.3f} / "
            f"{math.degrees(s['max_final_rotation_error_rad']):.3f} | {s['failures'] or '-'} |"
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

    conv, runs, low = grid("converged"), grid("runs"), grid("convergence_lower_95")
    panels = [
        ("convergence_rate", "convergence rate (converged/runs, 95 % lower bound)", 1.0, "{:.0%}"),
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
                    text = fmt.format(g[i, j])
                    if key == "convergence_rate":  # k/n and the 95 % lower bound beside the rate
                        text = f"{int(conv[i, j])}/{int(runs[i, j])}\n>= {low[i, j]:.0%}"
                    ax.text(j, i, text, ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle("Fault matrix: estimator x camera fault (1 px noise; random starts)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _key(r: dict[str, Any]) -> tuple[str, str, int, int]:
    return (str(r["estimator"]), str(r["cell"]), int(r["start"]), int(r["seed"]))


def _run_loop(cases: list[Case], out: Path, jobs: int) -> tuple[list[dict[str, Any]], float]:
    csv_path = out / "results.csv"
    done = read_rows(csv_path)
    have = {_key(r) for r in done}
    todo = [c for c in cases if (c.estimator, c.cell, c.start, c.scenario.seed) not in have]
    if done:
        print(f"{len(cases) - len(todo)} case(s) already in {csv_path}; running the {len(todo)} missing", flush=True)
    t0 = time.perf_counter()
    if todo:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(max(1, min(jobs, len(todo)))) as pool, csv_path.open("a", newline="", encoding="utf-8") as fh:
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
    wanted = {(c.estimator, c.cell, c.start, c.scenario.seed) for c in cases}
    rows = [r for r in read_rows(csv_path) if _key(r) in wanted]
    return rows, time.perf_counter() - t0


def _spec_with_overrides(path: Path, *, starts: int | None, duration: float | None,
                         estimators: list[str] | None) -> SweepSpec:
    """The sweep file's spec with the command line's ``--starts``, ``--duration`` and ``--estimators`` applied."""
    spec = load_sweep(path)
    if starts is not None:
        spec = dataclasses.replace(spec, starts=starts)
    if duration is not None:
        spec = dataclasses.replace(spec, scenario={**spec.scenario, "duration": duration})
    if estimators:
        axes = dict(spec.axes)
        if "estimator" in axes:
            axes["estimator"] = [e for e in axes["estimator"] if e in estimators]
        else:
            axes = {"estimator": list(estimators), **axes}
        spec = dataclasses.replace(spec, axes=axes)
    return spec


def _run_cli(matrix: Path, out: Path, jobs: int, cells: list[str] | None, *, starts: int | None = None,
             duration: float | None = None, estimators: list[str] | None = None,
             cell_starts: dict[str, int] | None = None) -> tuple[list[dict[str, Any]], float]:
    """Each sweep file through ``crs-pbvs sweep OUT/sweep_<name>.yaml --out OUT/sweep_<name>`` (resumable).

    The file run is the sweep file with the command line's overrides applied (written next to its results, so
    the run can be repeated as is); its ``results.parquet`` is read back.
    """
    import pandas as pd

    files = _files(matrix)
    if cells:  # run in the order given (the priority), tabulate in the table's order
        files = sorted((f for f in files if f.stem in cells), key=lambda f: cells.index(f.stem))
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for path in files:
        n = (cell_starts or {}).get(path.stem, starts)
        spec = _spec_with_overrides(path, starts=n, duration=duration, estimators=estimators)
        if not spec.axes.get("estimator", [None]):
            continue
        folder = out / f"sweep_{path.stem}"
        sweep_file = out / f"sweep_{path.stem}.yaml"
        sweep_file.write_text(f"# {path} with the overrides of scripts/fault_matrix.py\n{spec.to_yaml()}",
                              encoding="utf-8")
        cmd = [str(Path(sys.executable).with_name("crs-pbvs")), "sweep", str(sweep_file), "--out", str(folder),
               "--jobs", str(jobs)]  # fmt: skip
        print("$", " ".join(cmd), flush=True)
        proc = subprocess.Popen(cmd)
        try:
            code = proc.wait()
        except KeyboardInterrupt:  # the sweep got the same Ctrl-C: let it write its finished cases and exit
            code = proc.wait()
        if code not in (0, INTERRUPTED):
            raise SystemExit(f"{' '.join(cmd)}: exit code {code}")
        for rec in pd.read_parquet(folder / "results.parquet").to_dict("records"):
            values = {str(k): v for k, v in rec.items() if str(k).startswith("faults.")}
            rows.append({
                "estimator": rec["estimator"],
                "cell": _cell_name(path.stem, values),
                "start": int(rec.get("start", 0)),
                "converged": bool(rec["converged"]),
                "time_to_converge_s": float(rec["time_to_converge_s"]) if rec["converged"] else math.nan,
                "final_translation_error_m": float(rec["final_translation_error_m"]),
                "final_rotation_error_rad": float(rec["final_rotation_error_rad"]),
                "failure": str(rec.get("failure") or ""),
                "wall_s": float(rec.get("wall_time_s", math.nan)),
            })  # fmt: skip
        if code == INTERRUPTED:  # Ctrl-C: the finished cases are on disk; tabulate them, run no further cell
            print(f"interrupted: tabulating the finished cases (the same command again finishes {folder})")
            break
    return rows, time.perf_counter() - t0


def _parse_cell_starts(text: str) -> dict[str, int]:
    """``"outliers=30,focal=5"`` -> {"outliers": 30, "focal": 5}; a clear error for anything else."""
    out: dict[str, int] = {}
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        if not name or not value.isdigit() or int(value) < 1:
            raise SystemExit(f"--cell-starts: expected CELL=N with N >= 1, comma-separated, got {item!r}")
        out[name] = int(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--matrix", type=Path, default=DEFAULT_MATRIX, help="sweep file or folder (default: %(default)s)")
    ap.add_argument("--out", type=Path, default=Path("out/fault_matrix"))
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2: the machine is shared)")
    ap.add_argument("--starts", type=int, help="override the sweep files' number of random starts")
    ap.add_argument("--cell-starts", default="",
                    help="per-cell overrides of --starts, e.g. outliers=30,focal=5 (cells by file name)")
    ap.add_argument("--estimators", help="comma-separated subset of the estimators")
    ap.add_argument("--cells", help="comma-separated subset of the sweep files (by name, e.g. none,outliers)")
    ap.add_argument("--duration", type=float, help="override the base scenario's duration, s")
    ap.add_argument("--cli", action="store_true", help="run through crs-pbvs sweep (in-process graph) instead")
    args = ap.parse_args(argv)
    estimators = args.estimators.split(",") if args.estimators else None
    cells = args.cells.split(",") if args.cells else None
    cell_starts = _parse_cell_starts(args.cell_starts)
    cases = build_cases(args.matrix, starts=args.starts, duration=args.duration, estimators=estimators, cells=cells,
                        cell_starts=cell_starts)
    if not cases:
        raise SystemExit("no case left after --estimators/--cells")
    est_order = list(dict.fromkeys(c.estimator for c in cases))
    cell_order = list(dict.fromkeys(c.cell for c in cases))
    print(f"fault matrix: {len(est_order)} estimators x {len(cell_order)} cells = {len(cases)} runs "
          f"on {args.jobs} worker(s)", flush=True)  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    if args.cli:
        rows, wall = _run_cli(args.matrix, args.out, args.jobs, cells, starts=args.starts, duration=args.duration,
                              estimators=estimators, cell_starts=cell_starts)
        runner = "crs-pbvs sweep, in-process graph"
    else:
        rows, wall = _run_loop(cases, args.out, args.jobs)
        runner = "ROS-free closed loop"
    summary = summarise(rows, est_order, cell_order)
    text = table(summary, runner, wall, len(rows), cases)
    (args.out / "table.md").write_text(text, encoding="utf-8")
    figure(summary, est_order, cell_order, args.out / "fault_matrix.png")
    print(text)
    print(f"wrote {args.out / 'table.md'}, {args.out / 'fault_matrix.png'}"
          + ("" if args.cli else f", {args.out / 'results.csv'}"))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
