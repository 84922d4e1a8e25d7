"""Monte Carlo sweeps: random initial configurations (object kept in view) and seeds, summarised per estimator.

Drawing is done here, deterministically from one seed; running each case is the caller's ``runner`` (the
CLI passes the in-process graph, one case per worker process with its own DDS domain).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from crs_robot_sim.kinematics import JOINT_LIMITS

from .scenario import Scenario, ScenarioError

#: Half-width (rad) of the box around the desired configuration that initial configurations are drawn from.
DEFAULT_SPREAD = 0.35


@dataclass(frozen=True)
class SweepCase:
    index: int
    scenario: Scenario


@dataclass(frozen=True)
class CaseOutcome:
    """What one case gave: converged or why not (``failure`` names the reason)."""

    index: int
    estimator: str
    converged: bool
    time_to_converge: float | None
    final_translation_error: float  # m
    final_rotation_error: float  # rad
    failure: str  # "" when converged; else e.g. "object left the image", "joint limit", "singularity", ...


def draw_cases(
    base: Scenario,
    runs: int,
    *,
    estimators: Sequence[str] | None = None,
    seed: int = 0,
    spread: float = DEFAULT_SPREAD,
    max_draws: int = 100_000,
) -> list[SweepCase]:
    """``runs`` scenarios per estimator: initial joints drawn uniformly in a box of half-width ``spread``
    around the desired configuration, clipped to the limits, kept only when the scenario is valid (cube
    fully in view, inside the limits, away from singularities); each case gets its own noise seed.
    The same initial configurations are used for every estimator, so estimators are compared on equal terms.
    """
    if runs < 1:
        raise ScenarioError(f"runs: expected at least 1, got {runs}")
    if not spread > 0:
        raise ScenarioError(f"spread: expected a half-width > 0 rad, got {spread}")
    rng = np.random.default_rng(seed)
    q_d = np.asarray(base.desired_joint_positions)
    starts: list[tuple[float, ...]] = []
    draws = 0
    while len(starts) < runs:
        if draws >= max_draws:
            raise ScenarioError(
                f"sweep: found only {len(starts)} valid initial configurations in {max_draws} draws; "
                "widen the scenario or lower --runs"
            )
        draws += 1
        q = np.clip(q_d + rng.uniform(-spread, spread, size=5), JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        try:
            base.replace(initial_joint_positions=q.tolist())
        except ScenarioError:
            continue
        starts.append(tuple(float(v) for v in q))
    names = list(estimators) if estimators else [base.estimator]
    cases: list[SweepCase] = []
    for name in names:
        for i, q0 in enumerate(starts):
            cases.append(
                SweepCase(len(cases), base.replace(initial_joint_positions=list(q0), estimator=name, seed=seed + i))
            )
    return cases


@dataclass(frozen=True)
class EstimatorSummary:
    estimator: str
    runs: int
    converged: int
    failures: dict[str, int]
    median_time_to_converge: float | None
    translation_error_p50: float
    translation_error_max: float
    rotation_error_p50: float
    rotation_error_max: float

    @property
    def convergence_rate(self) -> float:
        return self.converged / self.runs if self.runs else 0.0


def summarise(outcomes: Iterable[CaseOutcome]) -> list[EstimatorSummary]:
    """Convergence rate, failure reasons and error statistics per estimator (order of first appearance)."""
    by_name: dict[str, list[CaseOutcome]] = {}
    for o in outcomes:
        by_name.setdefault(o.estimator, []).append(o)
    out = []
    for name, group in by_name.items():
        failures: dict[str, int] = {}
        for o in group:
            if not o.converged:
                failures[o.failure or "did not converge"] = failures.get(o.failure or "did not converge", 0) + 1
        times = [o.time_to_converge for o in group if o.converged and o.time_to_converge is not None]
        et = np.array([o.final_translation_error for o in group])
        er = np.array([o.final_rotation_error for o in group])
        out.append(
            EstimatorSummary(
                estimator=name,
                runs=len(group),
                converged=sum(o.converged for o in group),
                failures=failures,
                median_time_to_converge=float(np.median(times)) if times else None,
                translation_error_p50=float(np.median(et)),
                translation_error_max=float(et.max()),
                rotation_error_p50=float(np.median(er)),
                rotation_error_max=float(er.max()),
            )
        )
    return out


def run_cases(
    cases: Sequence[SweepCase],
    runner: Callable[[SweepCase], CaseOutcome],
    *,
    progress: Callable[[int, int, CaseOutcome], None] | None = None,
) -> list[CaseOutcome]:
    """Run cases in order with ``runner`` (sequential; the CLI parallelises over processes)."""
    outcomes = []
    for k, case in enumerate(cases):
        outcome = runner(case)
        outcomes.append(outcome)
        if progress is not None:
            progress(k + 1, len(cases), outcome)
    return outcomes
