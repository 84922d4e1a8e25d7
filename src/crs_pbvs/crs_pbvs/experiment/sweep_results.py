"""A sweep's results folder: ``results.parquet`` (one row per finished case), ``sweep.yaml``, ``software.yaml``.

The Parquet file is rewritten whole and atomically (temporary file, fsync, rename) as cases finish, so it
is always a complete, readable file holding every case finished up to its last write, and a crash or
Ctrl-C never leaves half a file. Opening a folder again checks that it holds the same sweep made by the
same software, and that its results file is intact; anything else is a :class:`SweepResultsError` and the
folder is left untouched.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from crs_common.validation import CrsValueError

from .sweep_grid import START_AXIS, SweepCase, SweepSpec

RESULTS_FILE = "results.parquet"
SWEEP_FILE = "sweep.yaml"
SOFTWARE_FILE = "software.yaml"
SUMMARY_FILE = "summary.txt"

#: The columns after the axes: what a case gave, and where and how long it ran.
OUTCOME_SCHEMA = pa.schema(
    [
        ("initial_joint_positions", pa.list_(pa.float64())),
        ("converged", pa.bool_()),
        ("time_to_converge_s", pa.float64()),  # null when it did not converge
        ("final_translation_error_m", pa.float64()),  # true |t| of T_Ed_E at the end
        ("final_rotation_error_rad", pa.float64()),  # true theta of T_Ed_E at the end
        ("estimate_rms_translation_m", pa.float64()),  # estimator vs ground truth over the run
        ("estimate_rms_rotation_rad", pa.float64()),
        ("frames", pa.int64()),
        ("estimate_failures", pa.int64()),
        ("failure", pa.string()),  # "" when converged, else the reason
        ("wall_time_s", pa.float64()),  # the case on its worker, imports included
        ("worker", pa.string()),
        ("host", pa.string()),
        ("pid", pa.int64()),
        ("ros_domain", pa.int64()),
        ("bag", pa.string()),
    ]
)
#: Columns that depend on where and when a case ran (not on the case).
RUN_COLUMNS = ("wall_time_s", "worker", "host", "pid", "ros_domain", "bag")


class SweepResultsError(CrsValueError):
    """A results folder that holds another sweep, other software's results or a damaged results file."""


def results_schema(spec: SweepSpec) -> pa.Schema:
    """``case``, ``key``, one column per axis (``start`` for the start pose), then :data:`OUTCOME_SCHEMA`."""
    fields = [pa.field("case", pa.int64()), pa.field("key", pa.string())]
    for name, values in spec.axes.items():
        try:
            fields.append(pa.field(name, pa.array(values).type))
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise SweepResultsError(f"axes: {name}: expected values of one type, got {values!r:.80}") from exc
    if spec.starts:
        fields.append(pa.field(START_AXIS, pa.int64()))
    return pa.schema([*fields, *OUTCOME_SCHEMA])


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class ResultsStore:
    """The rows of one sweep's results folder, keyed by case index (each case at most once)."""

    def __init__(self, folder: Path, spec: SweepSpec, cases: Sequence[SweepCase], versions: dict[str, str]) -> None:
        self.folder = folder
        self.path = folder / RESULTS_FILE
        self.schema = results_schema(spec)
        self.cases = list(cases)
        self.rows: dict[int, dict[str, Any]] = {}
        self._open(spec, versions)

    def _open(self, spec: SweepSpec, versions: dict[str, str]) -> None:
        sweep_path, software_path = self.folder / SWEEP_FILE, self.folder / SOFTWARE_FILE
        if self.folder.exists() and not self.folder.is_dir():
            raise SweepResultsError(f"{self.folder}: expected a results folder, got a file")
        if sweep_path.exists():
            try:
                saved = yaml.safe_load(sweep_path.read_text(encoding="utf-8"))
            except yaml.YAMLError as exc:
                raise SweepResultsError(f"{sweep_path}: not valid YAML ({str(exc).splitlines()[0]})") from exc
            if saved != yaml.safe_load(spec.to_yaml()):
                raise SweepResultsError(
                    f"{self.folder} holds another sweep (its {SWEEP_FILE} differs from this one); "
                    "choose another --out or rerun that sweep"
                )
            saved_versions = yaml.safe_load(software_path.read_text(encoding="utf-8")) if software_path.exists() else {}
            if saved_versions != versions:
                from .sweep_case import version_differences

                diff = "; ".join(version_differences(versions, saved_versions or {}))
                raise SweepResultsError(f"{self.folder} holds results of other software ({diff}); choose another --out")
            if self.path.exists():
                self._load()
        elif self.folder.exists() and any(self.folder.iterdir()):
            raise SweepResultsError(f"{self.folder}: not empty and not a sweep's results folder (no {SWEEP_FILE})")
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            _write_text(sweep_path, spec.to_yaml())
            _write_text(software_path, yaml.safe_dump(versions, sort_keys=False))

    def _load(self) -> None:
        try:
            table = pq.read_table(self.path)
        except (pa.ArrowException, OSError) as exc:
            raise SweepResultsError(
                f"{self.path}: not a readable Parquet file ({str(exc).splitlines()[0]}); "
                "move it away to rerun every case"
            ) from exc
        if table.schema.names != self.schema.names:
            raise SweepResultsError(
                f"{self.path}: expected the columns {', '.join(self.schema.names)}, got {', '.join(table.schema.names)}"
            )
        for row in table.to_pylist():
            index = row["case"]
            if not isinstance(index, int) or not 0 <= index < len(self.cases):
                raise SweepResultsError(f"{self.path}: case {index!r} is not in this sweep of {len(self.cases)} cases")
            if row["key"] != self.cases[index].key:
                raise SweepResultsError(
                    f"{self.path}: case {index} is {row['key']!r} there but {self.cases[index].key!r} in this sweep"
                )
            if index in self.rows:
                raise SweepResultsError(f"{self.path}: case {index} appears twice")
            self.rows[index] = row

    def missing(self) -> list[SweepCase]:
        return [c for c in self.cases if c.index not in self.rows]

    def add(self, outcome: dict[str, Any]) -> dict[str, Any]:
        """Record a case's outcome (from :func:`~crs_pbvs.experiment.sweep_case.run_case`); the full row."""
        case = self.cases[outcome["case"]]
        if case.index in self.rows:
            raise SweepResultsError(f"case {case.index} finished twice")
        row: dict[str, Any] = dict.fromkeys(self.schema.names)
        row.update({"key": case.key, **case.values})
        row["initial_joint_positions"] = [float(v) for v in case.scenario.initial_joint_positions]
        row.update(outcome)
        for name in ("final_translation_error_m", "final_rotation_error_rad"):
            if row[name] is None:
                row[name] = math.inf
        self.rows[case.index] = row
        return row

    def table(self) -> pa.Table:
        return pa.Table.from_pylist([self.rows[i] for i in sorted(self.rows)], schema=self.schema)

    def flush(self) -> None:
        """Write every row to ``results.parquet`` (atomically)."""
        tmp = self.path.with_name(f".{RESULTS_FILE}.tmp")
        with tmp.open("wb") as fh:
            pq.write_table(self.table(), fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)
        _fsync_dir(self.folder)


# -- summary --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GroupSummary:
    """Outcomes of the cases sharing one value of one axis."""

    axis: str
    value: Any
    cases: int
    converged: int
    median_time_to_converge_s: float | None
    translation_error_p50_m: float
    translation_error_max_m: float
    rotation_error_p50_rad: float
    rotation_error_max_rad: float
    failures: dict[str, int]

    @property
    def convergence_rate(self) -> float:
        return self.converged / self.cases if self.cases else 0.0


def _group(axis: str, value: Any, rows: list[dict[str, Any]]) -> GroupSummary:
    failures: dict[str, int] = {}
    for r in rows:
        if not r["converged"]:
            failures[r["failure"] or "did not converge"] = failures.get(r["failure"] or "did not converge", 0) + 1
    times = [r["time_to_converge_s"] for r in rows if r["converged"] and r["time_to_converge_s"] is not None]
    et = np.array([r["final_translation_error_m"] for r in rows], dtype=float)
    er = np.array([r["final_rotation_error_rad"] for r in rows], dtype=float)
    return GroupSummary(
        axis=axis,
        value=value,
        cases=len(rows),
        converged=sum(bool(r["converged"]) for r in rows),
        median_time_to_converge_s=float(np.median(times)) if times else None,
        translation_error_p50_m=float(np.median(et)),
        translation_error_max_m=float(et.max()),
        rotation_error_p50_rad=float(np.median(er)),
        rotation_error_max_rad=float(er.max()),
        failures=failures,
    )


def summarise(rows: Iterable[dict[str, Any]], axes: Sequence[str]) -> list[GroupSummary]:
    """One summary over all cases (axis ``"all"``), then one per value of each axis (not per start pose)."""
    rows = list(rows)
    if not rows:
        return []
    out = [_group("all", "", rows)]
    for axis in axes:
        if axis == START_AXIS:
            continue
        groups: dict[str, tuple[Any, list[dict[str, Any]]]] = {}
        for r in rows:
            groups.setdefault(json.dumps(r[axis]), (r[axis], []))[1].append(r)
        out.extend(_group(axis, value, members) for value, members in groups.values())
    return out


def summary_table(groups: Sequence[GroupSummary]) -> str:
    """The summary as a fixed-width text table, one line per axis value."""
    header = (
        f"{'axis':<28} {'value':<14} {'converged':>13} {'t_conv p50':>10} {'|t| p50':>10} {'|t| max':>10} "
        f"{'theta p50':>10} {'theta max':>10}  failures"
    )
    lines = [header]
    for g in groups:
        value = g.value if isinstance(g.value, str) else json.dumps(g.value)
        t_conv = "n/a" if g.median_time_to_converge_s is None else f"{g.median_time_to_converge_s:.2f} s"
        failures = ", ".join(f"{k}: {v}" for k, v in sorted(g.failures.items())) or "none"
        lines.append(
            f"{g.axis:<28} {value:<14} {g.converged:>5}/{g.cases:<4}{100 * g.convergence_rate:3.0f}% {t_conv:>10} "
            f"{_mm(g.translation_error_p50_m):>10} {_mm(g.translation_error_max_m):>10} "
            f"{_deg(g.rotation_error_p50_rad):>10} {_deg(g.rotation_error_max_rad):>10}  {failures}"
        )
    return "\n".join(lines)


def _mm(m: float) -> str:
    return f"{m * 1000:.3f} mm" if math.isfinite(m) else "n/a"


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.3f} deg" if math.isfinite(rad) else "n/a"
