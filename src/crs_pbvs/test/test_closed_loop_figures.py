"""The figures command of the README (scripts/figures_servo.py) runs and writes the paper's Figures 11-16."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from crs_pbvs.experiment.closed_loop import run_closed_loop
from crs_pbvs.experiment.scenario import load_scenario

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "figures_servo.py"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def figures_servo():
    spec = importlib.util.spec_from_file_location("figures_servo", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_command_writes_figures_11_to_16(figures_servo, tmp_path, capsys):
    scenario_file = tmp_path / "short.yaml"
    scenario_file.write_text("duration: 1.0\n", encoding="utf-8")
    out = tmp_path / "figs"
    assert figures_servo.main(["--scenario", str(scenario_file), "--out", str(out), "--estimators", "epnp"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["fig11_x.png", "fig12_y.png", "fig13_z.png", "fig14_roll.png", "fig15_pitch.png", "fig16_yaw.png"]
    for p in out.iterdir():
        assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000
    assert "epnp: converged False" in capsys.readouterr().out  # 1 s is too short, and it says so


def test_a_bad_scenario_is_an_error_message_not_a_traceback(figures_servo, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("gain: -1\n", encoding="utf-8")
    assert figures_servo.main(["--scenario", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "gain" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_plotted_angles_are_continuous_and_end_at_the_desired_values(figures_servo):
    run = run_closed_loop(load_scenario(None), estimator="exact")
    series = figures_servo.pose_series(run.trajectory.T_camera_object_true)
    desired = figures_servo.pose_series(run.T_cameradesired_object[None])[0]
    assert np.max(np.abs(np.diff(series[:, 3:], axis=0))) < 5.0  # deg per image: no +-360 jumps
    for i in range(3, 6):
        end = figures_servo._near(series[:, i], desired[i])[-1]
        assert end == pytest.approx(desired[i], abs=0.5)
    np.testing.assert_allclose(series[-1, :3], desired[:3], atol=0.5)  # mm
