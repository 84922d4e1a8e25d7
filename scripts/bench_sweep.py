"""Parallel efficiency of a sweep on an embedded local Dask cluster.

efficiency = (sum of the cases' wall times) / (sweep wall time x workers), all measured in this one run: 1.0
when no worker ever waits for work. The sweep wall time runs from the first case submitted to the last
result written (the cluster's start-up and the version check are reported beside it, and a second figure
counts them in). Case wall times are measured on the workers around the whole case (graph build, DDS
discovery, the simulated run, tear-down).

    python scripts/bench_sweep.py --cases 40 --workers 2 --duration 3
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from crs_common.environment import ensure_environment_prefix
from crs_pbvs.experiment.sweep import run_sweep
from crs_pbvs.experiment.sweep_grid import spec_from_dict

ESTIMATORS = ["posit", "posit_refined", "epnp", "ekf"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=40, help="cases, a multiple of 4 (default 40)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per case (default 3)")
    parser.add_argument("--limit", type=float, default=0.9, help="exit 1 below this efficiency (default 0.9)")
    parser.add_argument("--out", default="out/bench_sweep.txt", help="table file (default out/bench_sweep.txt)")
    args = parser.parse_args()
    if args.cases < 4 or args.cases % 4:
        parser.error(f"--cases: expected a multiple of 4, got {args.cases}")
    ensure_environment_prefix()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    spec = spec_from_dict(
        {"scenario": {"duration": args.duration, "pixel_noise": 0.5}, "starts": args.cases // 4,
         "axes": {"estimator": ESTIMATORS}}
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        report = run_sweep(spec, Path(tmp) / "bench", workers=args.workers, figures=False)
        total_s = time.perf_counter() - t0
    with_startup = report.case_wall_sum_s / ((report.startup_s + report.busy_s) * report.workers)
    mean = report.case_wall_sum_s / max(report.ran, 1)
    lines = [
        f"sweep benchmark: {report.ran} cases ({args.duration:g} s simulated each, 4 estimators, 0.5 px noise) "
        f"on a local cluster of {report.workers} workers",
        f"  sum of case wall times        {report.case_wall_sum_s:8.1f} s (mean {mean:.2f} s)",
        f"  sweep wall time               {report.busy_s:8.1f} s (first submission to last result)",
        f"  cluster start + version check {report.startup_s:8.1f} s",
        f"  whole command                 {total_s:8.1f} s (summary and results file included)",
        f"  efficiency                    {report.efficiency:8.3f}  (sum of case wall / (sweep wall x workers))",
        f"  efficiency with start-up      {with_startup:8.3f}",
        f"  load average at the end       {' '.join(f'{v:.1f}' for v in os.getloadavg())} (shared machine)",
    ]
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n", encoding="utf-8")
    if report.efficiency < args.limit:
        print(f"efficiency {report.efficiency:.3f} is below {args.limit}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
