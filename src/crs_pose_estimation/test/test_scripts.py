"""The benchmark and figure commands of the README run (small sizes) and write what they promise."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

SCRIPTS = Path(__file__).resolve().parents[3] / "scripts"


def load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_figures_command_writes_six_figures_and_an_overview(tmp_path: Path) -> None:
    assert load("figures_estimation").main(["--duration", "2", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    expected = ["fig05_x", "fig06_y", "fig07_z", "fig08_phi", "fig09_alpha", "fig10_psi", "overview"]
    assert names == [f"{n}.png" for n in expected]
    assert "EKF / POSIT" in (tmp_path / "summary.md").read_text()


@pytest.mark.slow
def test_benchmark_quick_run_writes_the_table(tmp_path: Path) -> None:
    out = tmp_path / "bench.md"
    assert load("bench_estimation").main(["--quick", "--out", str(out)]) == 0
    text = out.read_text()
    for needle in ("CRLB", "cv2 SQPNP", "cv2 ITERATIVE", "| 1 | ekf |", "PoseEKF.update()", "Machine:"):
        assert needle in text
