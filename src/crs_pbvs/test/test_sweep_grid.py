"""Sweep grids, results folders and failure reasons, without a cluster or a ROS graph."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyarrow.parquet as pq
import pytest

from crs_pbvs.experiment.scenario import load_scenario
from crs_pbvs.experiment.sweep_case import classify_failure, domain_range, software_versions, version_differences
from crs_pbvs.experiment.sweep_figures import make_sweep_figures
from crs_pbvs.experiment.sweep_grid import (
    SweepError,
    build_cases,
    load_sweep,
    set_field,
    shorthand_spec,
    spec_from_dict,
)
from crs_pbvs.experiment.sweep_results import ResultsStore, SweepResultsError, summarise

GRID = {
    "scenario": {"duration": 1.0},
    "seed": 7,
    "starts": 3,
    "axes": {"estimator": ["posit", "ekf"], "pixel_noise": [0.0, 1.5]},
}


def test_the_grid_is_the_product_of_the_axes_times_the_starts_and_is_reproducible():
    spec = spec_from_dict(GRID)
    cases = build_cases(spec)
    assert len(cases) == 2 * 2 * 3 and [c.index for c in cases] == list(range(12))
    assert len({c.key for c in cases}) == 12
    again = build_cases(spec_from_dict(GRID))
    assert [c.scenario for c in again] == [c.scenario for c in cases]  # a case depends only on file and index
    # the last axis varies fastest, starts innermost
    assert cases[0].values == {"estimator": "posit", "pixel_noise": 0.0, "start": 0}
    assert cases[4].values == {"estimator": "posit", "pixel_noise": 1.5, "start": 1}
    assert cases[11].scenario.estimator == "ekf" and cases[11].scenario.pixel_noise == 1.5
    # the same start poses for every combination of the other axes, each with its own noise seed
    starts = {c.values["start"]: c.scenario.initial_joint_positions for c in cases}
    for c in cases:
        assert c.scenario.initial_joint_positions == starts[c.values["start"]]
        assert c.scenario.seed == c.values["start"]  # base seed 0 + start index
        assert c.scenario.duration == 1.0
    assert len(set(starts.values())) == 3
    # another draw seed, other start poses
    other = build_cases(spec_from_dict({**GRID, "seed": 8}))
    assert other[0].scenario.initial_joint_positions != cases[0].scenario.initial_joint_positions


def test_start_poses_keep_the_cube_in_view_and_a_seed_axis_sets_the_noise_seed():
    cases = build_cases(spec_from_dict({"starts": 4, "axes": {"seed": [5, 6]}}))
    for c in cases:
        c.scenario.replace()  # revalidated: in the limits, away from singularities, cube fully in view
        assert c.scenario.seed == c.values["seed"]
    q_d = np.array(cases[0].scenario.desired_joint_positions)
    for c in cases:
        assert np.all(np.abs(np.array(c.scenario.initial_joint_positions) - q_d) <= 0.35 + 1e-12)


def test_the_shorthand_is_a_grid_of_estimators_times_starts():
    spec = shorthand_spec(load_scenario(), 2, estimators=["posit", "epnp"], seed=3)
    same = spec_from_dict({"seed": 3, "starts": 2, "axes": {"estimator": ["posit", "epnp"]}})
    assert spec == same
    assert [c.scenario for c in build_cases(spec)] == [c.scenario for c in build_cases(same)]


def test_set_field_sets_nested_fields_by_dotted_name_without_touching_the_input():
    data = {"a": 1, "faults": {"outlier_probability": 0.0, "drop_probability": 0.0}}
    out = set_field(data, "faults.outlier_probability", 0.05)
    assert out == {"a": 1, "faults": {"outlier_probability": 0.05, "drop_probability": 0.0}}
    assert data["faults"]["outlier_probability"] == 0.0
    with pytest.raises(SweepError, match="expected a to be a mapping of nested fields"):
        set_field(data, "a.b", 1)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"axis": {}}, "unknown key(s) axis; valid keys: scenario, seed, starts, start_spread, axes"),
        ({"axes": {"estimatr": ["posit"]}}, "unknown scenario field 'estimatr'; valid fields: initial_joint_positions"),
        ({"axes": {"estimator.name": ["posit"]}}, "expected estimator to be a mapping of nested fields"),
        ({"axes": {"estimator": "posit"}}, "expected a non-empty list of values, got 'posit'"),
        ({"axes": {"pixel_noise": [1.0, 1.0]}}, "expected distinct values"),
        ({"axes": {"estimator": ["posit", "kalman"]}}, "estimator: expected one of posit, posit_refined, epnp, ekf"),
        ({"axes": {"pixel_noise": [-1.0]}}, "pixel_noise: expected a standard deviation >= 0 px"),
        ({"starts": -1}, "starts: expected an integer >= 0, got -1"),
        ({"starts": 2, "axes": {"initial_joint_positions": [[0.24, 0.2, 1.47, -0.16, 0.54]]}}, "keep one"),
        ({"scenario": {"durations": 1}}, "unknown field(s) durations"),
    ],
)
def test_a_malformed_sweep_is_an_error_naming_what_is_wrong(data, message, tmp_path):
    path = tmp_path / "bad.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_a_sweep_file_names_its_base_scenario_relative_to_itself(tmp_path):
    (tmp_path / "base.yaml").write_text("duration: 3.0\ngain: 0.7\n")
    (tmp_path / "s.yaml").write_text("scenario: base.yaml\naxes:\n  gain: [0.3, 0.9]\n")
    cases = build_cases(load_sweep(tmp_path / "s.yaml"))
    assert [(c.scenario.duration, c.scenario.gain) for c in cases] == [(3.0, 0.3), (3.0, 0.9)]


def _outcome(index: int, converged: bool, e: float) -> dict:
    return {
        "case": index, "converged": converged, "time_to_converge_s": 9.0 if converged else None,
        "final_translation_error_m": e, "final_rotation_error_rad": e, "estimate_rms_translation_m": 0.0,
        "estimate_rms_rotation_rad": 0.0, "frames": 10, "estimate_failures": 0,
        "failure": "" if converged else "joint limit", "wall_time_s": 1.0, "worker": "w", "host": "h",
        "pid": 1, "ros_domain": 43, "bag": None,
    }  # fmt: skip


def test_results_are_reloaded_exactly_and_a_rerun_sees_only_the_missing_cases(tmp_path):
    spec = spec_from_dict(GRID)
    cases = build_cases(spec)
    store = ResultsStore(tmp_path / "out", spec, cases, software_versions())
    assert len(store.missing()) == 12
    for i, e in ((3, 1e-4 / 3), (0, math.pi)):
        store.add(_outcome(i, i == 3, e))
    store.flush()
    again = ResultsStore(tmp_path / "out", spec, cases, software_versions())
    assert sorted(again.rows) == [0, 3] and len(again.missing()) == 10
    assert again.rows[3]["final_translation_error_m"] == 1e-4 / 3  # bit-exact through Parquet
    assert again.rows[3]["estimator"] == "posit" and again.rows[3]["start"] == 0 and again.rows[3]["pixel_noise"] == 1.5
    table = pq.read_table(tmp_path / "out" / "results.parquet")
    assert table.column("case").to_pylist() == [0, 3]
    with pytest.raises(SweepResultsError, match="finished twice"):
        again.add(_outcome(3, True, 0.0))


def test_a_damaged_results_file_is_an_error_and_is_left_untouched(tmp_path):
    spec = spec_from_dict(GRID)
    cases = build_cases(spec)
    store = ResultsStore(tmp_path, spec, cases, software_versions())
    store.add(_outcome(1, True, 0.001))
    store.flush()
    path = tmp_path / "results.parquet"
    damaged = path.read_bytes()[:-40] + b"\0" * 40
    path.write_bytes(damaged)
    with pytest.raises(SweepResultsError, match="not a readable Parquet file"):
        ResultsStore(tmp_path, spec, cases, software_versions())
    assert path.read_bytes() == damaged


def test_a_folder_of_another_sweep_or_other_software_is_refused(tmp_path):
    spec = spec_from_dict(GRID)
    ResultsStore(tmp_path, spec, build_cases(spec), software_versions())
    other = spec_from_dict({**GRID, "seed": 1})
    with pytest.raises(SweepResultsError, match="holds another sweep"):
        ResultsStore(tmp_path, other, build_cases(other), software_versions())
    versions = {**software_versions(), "numpy": "0.0.1"}
    with pytest.raises(SweepResultsError, match=r"other software \(numpy 0.0.1 here, .* there\)"):
        ResultsStore(tmp_path, spec, build_cases(spec), versions)
    (tmp_path / "stray").mkdir()
    (tmp_path / "stray" / "x.txt").write_text("x")
    with pytest.raises(SweepResultsError, match="not a sweep's results folder"):
        ResultsStore(tmp_path / "stray", spec, build_cases(spec), software_versions())


def test_summary_per_axis_value_and_figures(tmp_path):
    spec = spec_from_dict(GRID)
    cases = build_cases(spec)
    store = ResultsStore(tmp_path, spec, cases, software_versions())
    for c in cases:
        store.add(_outcome(c.index, c.scenario.estimator == "ekf" or c.index % 3 == 0, 1e-4 * (c.index + 1)))
    rows = [store.rows[i] for i in sorted(store.rows)]
    groups = {(g.axis, str(g.value)): g for g in summarise(rows, spec.axis_names)}
    assert groups[("all", "")].cases == 12
    assert groups[("estimator", "ekf")].converged == 6 and groups[("estimator", "posit")].converged == 2
    assert groups[("estimator", "posit")].failures == {"joint limit": 4}
    assert groups[("pixel_noise", "1.5")].cases == 6 and not any(a == "start" for a, _ in groups)
    figures = make_sweep_figures(rows, tmp_path / "figures", spec.scenario, "test")
    assert [p.name for p in figures] == ["convergence_rate.png", "final_errors.png"]
    assert all(p.stat().st_size > 10_000 for p in figures)


def test_failure_reasons_come_from_the_controller_status_times():
    def result(**status: float) -> SimpleNamespace:
        return SimpleNamespace(converged=False, status_time=status, estimate_failures=0)

    assert classify_failure(SimpleNamespace(converged=True, status_time={}, estimate_failures=0)) == ""
    assert classify_failure(result(halted_singularity=1.0)) == "singularity"
    assert classify_failure(result(at_joint_limit=2.0, servoing=3.0)) == "joint limit"
    assert classify_failure(result(at_joint_limit=0.4, servoing=3.0)) == "too slow for the scenario duration"
    misled = "estimate at the goal, true pose not (estimator bias or jitter)"
    assert classify_failure(result(servoing=3.0, converged=4.0)) == misled
    assert classify_failure(result(servoing=9.6, converged=0.4)) == "too slow for the scenario duration"
    assert classify_failure(result(at_joint_limit=2.0, converged=4.0)) == "joint limit"  # in the order tested
    lost = SimpleNamespace(converged=False, status_time={"no_estimate": 3.0}, estimate_failures=5)
    assert classify_failure(lost) == "object out of view or estimator failed"


def test_versions_and_domains(monkeypatch):
    mine = software_versions()
    assert {"crs_pbvs", "numpy", "distributed", "python"} <= set(mine)
    assert version_differences(mine, {**mine, "numpy": "1.0"}) == [f"numpy {mine['numpy']} here, 1.0 there"]
    monkeypatch.setenv("CRS_SWEEP_DOMAIN_BASE", "43")
    monkeypatch.setenv("CRS_SWEEP_DOMAIN_COUNT", "7")
    assert domain_range() == range(43, 50)
    monkeypatch.setenv("CRS_SWEEP_DOMAIN_COUNT", "70")
    with pytest.raises(ValueError, match=r"expected domains within 0\.\.101, got 43\.\.112"):
        domain_range()


def test_a_sweep_file_in_the_docs_parses(tmp_path):
    text = Path(__file__).resolve().parents[1] / "crs_pbvs" / "experiment" / "sweep_grid.py"
    block = text.read_text().split("A sweep file is YAML::")[1].split("Every key is optional")[0]
    (tmp_path / "base.yaml").write_text("duration: 2.0\n")
    import textwrap

    yaml_text = textwrap.dedent(block)
    (tmp_path / "doc.yaml").write_text(yaml_text)
    assert len(build_cases(load_sweep(tmp_path / "doc.yaml"))) == 2 * 2 * 2 * 10


def test_a_case_refuses_to_run_on_other_software():
    from crs_pbvs.experiment.sweep_case import SweepVersionError, run_case

    expected = {**software_versions(), "crs_pbvs": "9.9.9"}
    with pytest.raises(SweepVersionError, match=r"runs other software: crs_pbvs 9\.9\.9 here, .* there"):
        run_case(0, load_scenario().to_dict(), expected)


def test_nested_fault_fields_are_axes_by_dotted_name():
    spec = spec_from_dict({"axes": {"faults.outlier_probability": [0, 0.05], "faults.drop_probability": [0.0, 0.1]}})
    cases = build_cases(spec)
    got = [(c.scenario.faults.outlier_probability, c.scenario.faults.drop_probability) for c in cases]
    assert got == [(0.0, 0.0), (0.0, 0.1), (0.05, 0.0), (0.05, 0.1)]
    with pytest.raises(SweepError, match="faults: unknown field"):
        build_cases(spec_from_dict({"axes": {"faults.nope": [1]}}))
    with pytest.raises(SweepError, match="faults is a group of fields; name one of them"):
        spec_from_dict({"axes": {"faults": [1]}})
