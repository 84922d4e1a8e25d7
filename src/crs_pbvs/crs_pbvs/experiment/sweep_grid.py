"""Sweep files: a grid of servo cases (the product of named axes, times a number of random start poses).

A sweep file is YAML::

    scenario: base.yaml        # the base scenario: a path (relative to this file) or a mapping of fields
    seed: 0                    # seed of the random start poses
    starts: 10                 # random initial joint configurations (cube kept in view); omit for none
    start_spread: 0.35         # half-width (rad) of the box around the desired joints they are drawn from
    axes:                      # the product of these, in this order (the last varies fastest)
      estimator: [posit, ekf]
      pixel_noise: [0.0, 1.0]
      faults.outlier_probability: [0.0, 0.05]   # a nested scenario field, by its dotted name

Every key is optional. Each case's parameters depend only on the file and the case's index, never on where
or when it runs: the start poses are drawn from ``seed`` alone (the same poses for every combination of the
other axes, so estimators are compared on equal terms), and each start pose gets the noise seed
``scenario.seed + start`` unless ``seed`` is an axis. Every case's scenario is validated before any runs.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from crs_common.validation import CrsValueError
from crs_robot_sim.kinematics import JOINT_LIMITS

from .scenario import Scenario, ScenarioError, load_scenario, read_yaml_file, scenario_from_dict

#: Half-width (rad) of the box around the desired configuration that start poses are drawn from.
DEFAULT_SPREAD = 0.35
SWEEP_KEYS = ("scenario", "seed", "starts", "start_spread", "axes")
#: The column of the start-pose index in the results.
START_AXIS = "start"


class SweepError(CrsValueError):
    """A malformed sweep file or an invalid grid (names the key, what was expected and what was received)."""


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep: the base scenario (all fields), the axes and the start poses."""

    scenario: dict[str, Any]
    axes: dict[str, list[Any]]
    starts: int = 0
    seed: int = 0
    start_spread: float = DEFAULT_SPREAD

    def to_dict(self) -> dict[str, Any]:
        """The sweep in its file form, base scenario inlined (what a results folder keeps as ``sweep.yaml``)."""
        return {
            "scenario": copy.deepcopy(self.scenario),
            "seed": self.seed,
            "starts": self.starts,
            "start_spread": self.start_spread,
            "axes": copy.deepcopy(self.axes),
        }

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @property
    def axis_names(self) -> list[str]:
        """Result columns naming a case: the axes, then ``start`` when there are start poses."""
        return [*self.axes, *([START_AXIS] if self.starts else [])]


@dataclass(frozen=True)
class SweepCase:
    """One case: its index in the grid, a key naming its axis values, and its scenario."""

    index: int
    key: str
    values: dict[str, Any]  # axis name -> value (and "start" -> start index)
    scenario: Scenario


def set_field(data: dict[str, Any], name: str, value: Any) -> dict[str, Any]:
    """A copy of the scenario mapping ``data`` with the field ``name`` (dotted for nested fields) set."""
    out = copy.deepcopy(data)
    parts = name.split(".")
    node = out
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if not isinstance(child, dict):
            where = ".".join(parts[: depth + 1])
            raise SweepError(f"axis {name}: expected {where} to be a mapping of nested fields, got {child!r}")
        node = child
    node[parts[-1]] = value
    return out


def _check_axis_name(name: Any, base: dict[str, Any]) -> str:
    if not isinstance(name, str) or not name or any(not p for p in name.split(".")):
        raise SweepError(f"axes: expected scenario field names (dotted for nested fields), got {name!r}")
    top = name.split(".")[0]
    if top not in base:
        raise SweepError(f"axes: unknown scenario field {top!r}; valid fields: {', '.join(base)}")
    if "." not in name and isinstance(base[top], dict):
        example = f"{name}.{next(iter(base[top]), 'x')}"
        raise SweepError(f"axes: {name} is a group of fields; name one of them, e.g. {example}")
    return name


def _plain(value: Any) -> Any:
    """YAML values as plain, JSON-able data (tuples as lists)."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def spec_from_dict(data: Any, *, base_dir: Path | None = None, source: str = "sweep") -> SweepSpec:
    """Validate a sweep mapping (see the module docstring); raises :class:`SweepError`."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SweepError(f"{source}: expected a mapping with keys from {', '.join(SWEEP_KEYS)}, got {data!r:.80}")
    unknown = sorted(str(k) for k in set(data) - set(SWEEP_KEYS))
    if unknown:
        hint = "; a scenario file? give it as --scenario FILE" if set(unknown) <= set(scenario_fields()) else ""
        raise SweepError(f"{source}: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(SWEEP_KEYS)}{hint}")
    raw = data.get("scenario")
    try:
        if raw is None:
            base = load_scenario(None)
        elif isinstance(raw, str):
            path = Path(raw)
            base = load_scenario(path if path.is_absolute() or base_dir is None else base_dir / path)
        elif isinstance(raw, dict):
            base = scenario_from_dict(raw)
        else:
            raise SweepError(f"scenario: expected a scenario file path or a mapping of fields, got {raw!r:.80}")
    except ScenarioError as exc:
        raise SweepError(f"{source}: scenario: {exc}") from exc
    seed, starts = data.get("seed", 0), data.get("starts", 0)
    for key, value in (("seed", seed), ("starts", starts)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise SweepError(f"{source}: {key}: expected an integer >= 0, got {value!r}")
    spread = data.get("start_spread", DEFAULT_SPREAD)
    if isinstance(spread, bool) or not isinstance(spread, int | float) or not 0 < spread <= np.pi:
        raise SweepError(f"{source}: start_spread: expected a half-width in (0, pi] rad, got {spread!r}")
    axes_raw = data.get("axes") or {}
    if not isinstance(axes_raw, dict):
        raise SweepError(f"{source}: axes: expected a mapping of field name -> list of values, got {axes_raw!r:.80}")
    base_dict = base.to_dict()
    axes: dict[str, list[Any]] = {}
    for name, values in axes_raw.items():
        try:
            _check_axis_name(name, base_dict)
        except SweepError as exc:
            raise SweepError(f"{source}: {exc}") from exc
        if not isinstance(values, list) or not values:
            raise SweepError(f"{source}: axes: {name}: expected a non-empty list of values, got {values!r:.80}")
        plain = [_plain(v) for v in values]
        texts = [json.dumps(v) for v in plain]
        if len(set(texts)) != len(texts):
            raise SweepError(f"{source}: axes: {name}: expected distinct values, got {values!r:.80}")
        axes[name] = plain
    if starts and "initial_joint_positions" in axes:
        raise SweepError(f"{source}: starts and an initial_joint_positions axis both set the start pose; keep one")
    return SweepSpec(scenario=base_dict, axes=axes, starts=starts, seed=seed, start_spread=float(spread))


def load_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep YAML file; raises :class:`SweepError` (unreadable file, bad YAML, bad key or value)."""
    p = Path(path)
    data = read_yaml_file(p, "sweep", SweepError)
    spec = spec_from_dict(data, base_dir=p.parent, source=str(p))
    build_cases(spec, source=str(p))  # every case valid before anything runs
    return spec


def shorthand_spec(
    scenario: Scenario, runs: int, *, estimators: list[str] | None = None, seed: int = 0
) -> SweepSpec:
    """Today's ``--runs N --estimators a,b --seed S``: N start poses times the estimators."""
    if runs < 1:
        raise SweepError(f"--runs: expected at least 1, got {runs}")
    axes = {"estimator": list(estimators)} if estimators else {}
    return spec_from_dict({"scenario": scenario.to_dict(), "seed": seed, "starts": runs, "axes": axes})


def draw_starts(base: Scenario, count: int, *, seed: int, spread: float, max_draws: int = 100_000) -> list[list[float]]:
    """``count`` initial configurations drawn uniformly in a box of half-width ``spread`` (rad) around the
    desired joints, clipped to the limits, kept when the scenario is valid from there (cube fully in view,
    inside the limits, away from singularities). Depends only on the arguments."""
    rng = np.random.default_rng(seed)
    q_d = np.asarray(base.desired_joint_positions)
    starts: list[list[float]] = []
    for _ in range(max_draws):
        if len(starts) == count:
            return starts
        q = np.clip(q_d + rng.uniform(-spread, spread, size=5), JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        try:
            base.replace(initial_joint_positions=q.tolist())
        except ScenarioError:
            continue
        starts.append([float(v) for v in q])
    if len(starts) == count:
        return starts
    raise SweepError(
        f"starts: found only {len(starts)} of {count} valid initial configurations in {max_draws} draws; "
        "widen the scenario, lower start_spread or ask for fewer starts"
    )


def case_key(values: dict[str, Any]) -> str:
    """A stable text naming a case by its axis values, e.g. ``estimator="ekf" pixel_noise=1.0 start=3``."""
    return " ".join(f"{name}={json.dumps(value)}" for name, value in values.items())


_GEOMETRY = ("desired_joint_positions", "object_pose", "hand_eye")


def build_cases(spec: SweepSpec, *, source: str = "sweep") -> list[SweepCase]:
    """Every case of the grid, in index order, each scenario validated (raises :class:`SweepError`)."""
    names = list(spec.axes)
    combos = list(itertools.product(*(spec.axes[n] for n in names))) if names else [()]
    starts_cache: dict[str, list[list[float]]] = {}
    cases: list[SweepCase] = []
    for combo in combos:
        values = dict(zip(names, combo, strict=True))
        try:
            data = spec.scenario
            for name, value in zip(names, combo, strict=True):
                data = set_field(data, name, value)
            scenario = scenario_from_dict(data) if not spec.starts else None
            if spec.starts:
                # validated once at the desired joints; each start was validated with this geometry when
                # drawn, so the cases only swap the start (and its noise seed) in
                probe = scenario_from_dict({**data, "initial_joint_positions": data["desired_joint_positions"]})
                geometry = json.dumps({k: _plain(data.get(k)) for k in _GEOMETRY})
                if geometry not in starts_cache:
                    starts_cache[geometry] = draw_starts(probe, spec.starts, seed=spec.seed, spread=spec.start_spread)
                for i, q0 in enumerate(starts_cache[geometry]):
                    seed = probe.seed if "seed" in spec.axes else int(spec.scenario["seed"]) + i
                    case_values = {**values, START_AXIS: i}
                    start = dataclasses.replace(probe, initial_joint_positions=tuple(q0), seed=seed)
                    cases.append(SweepCase(len(cases), case_key(case_values), case_values, start))
            else:
                assert scenario is not None
                cases.append(SweepCase(len(cases), case_key(values), values, scenario))
        except (ScenarioError, SweepError) as exc:
            raise SweepError(f"{source}: case {case_key(values) or '(base)'}: {exc}") from exc
    return cases


def scenario_fields() -> list[str]:
    """The top-level scenario field names (what an axis may name, dotted into nested ones)."""
    return [f.name for f in dataclasses.fields(Scenario)]
