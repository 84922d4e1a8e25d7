"""scripts/fault_matrix.py on a tiny matrix: the cases are those of the sweep files, one row per case, a table
and a figure, and a rerun with the same --out runs only the missing cases."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import fault_matrix  # noqa: E402


def test_the_cases_are_the_sweep_files_cases() -> None:
    cases = fault_matrix.build_cases(ROOT / "sweeps" / "fault_matrix")
    cells = list(dict.fromkeys(c.cell for c in cases))
    assert cells == ["none", "outliers 0.05", "drops 0.3", "latency 0.1", "occlusion 0.2", "focal 0.02",
                     "principal_point 5", "hand_eye [0.002,0,0,0.00873,0,0]"]  # fmt: skip
    assert {c.estimator for c in cases} == {"posit", "epnp", "posit_ransac", "ekf"}
    by_start = {}
    for c in cases:  # the same start poses and noise seeds in every cell and for every estimator
        by_start.setdefault(c.start, set()).add((c.scenario.initial_joint_positions, c.scenario.seed))
    assert all(len(v) == 1 for v in by_start.values()) and len(by_start) == 3
    outl = [c for c in cases if c.cell == "outliers 0.05"]
    assert all(c.scenario.faults.outlier_probability == 0.05 for c in outl)
    he = [c for c in cases if c.cell.startswith("hand_eye")]
    assert all(c.scenario.faults.hand_eye_error == (0.002, 0.0, 0.0, 0.00873, 0.0, 0.0) for c in he)


def test_cell_starts_override_the_starts_per_cell() -> None:
    cases = fault_matrix.build_cases(ROOT / "sweeps" / "fault_matrix", starts=4, cells=["outliers", "focal"],
                                     cell_starts=fault_matrix._parse_cell_starts("focal=2"))  # fmt: skip
    per_cell = {cell: sorted({c.start for c in cases if c.cell == cell}) for cell in ("outliers 0.05", "focal 0.02")}
    assert per_cell == {"outliers 0.05": [0, 1, 2, 3], "focal 0.02": [0, 1]}
    with pytest.raises(SystemExit, match="expected CELL=N"):
        fault_matrix._parse_cell_starts("focal=0")


@pytest.mark.parametrize(("k", "n"), [(20, 20), (19, 20), (10, 10), (1, 30), (47, 50)])
def test_the_lower_bound_is_the_exact_one_sided_clopper_pearson_bound(k: int, n: int) -> None:
    from scipy.stats import binom

    low = fault_matrix.clopper_pearson_lower(k, n)
    # at the bound, k or more successes have probability 5 % (the definition); above it, more
    assert binom.sf(k - 1, n, low) == pytest.approx(0.05, abs=1e-9)
    assert binom.sf(k - 1, n, low + 1e-3) > 0.05
    if k == n:
        assert low == pytest.approx(0.05 ** (1 / n))  # the closed form: p^n = 0.05 (20 of 20: 86 %)
    assert fault_matrix.clopper_pearson_lower(0, n) == 0.0


@pytest.mark.slow
def test_a_tiny_matrix_runs_and_resumes(tmp_path: Path) -> None:
    cmd = [sys.executable, str(ROOT / "scripts" / "fault_matrix.py"), "--starts", "1", "--estimators",
           "posit_ransac", "--cells", "none,outliers", "--duration", "0.5", "--jobs", "1", "--out", str(tmp_path)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert [(r["cell"], r["estimator"]) for r in sorted(rows, key=lambda r: r["cell"])] == [
        ("none", "posit_ransac"), ("outliers 0.05", "posit_ransac")]
    assert (tmp_path / "fault_matrix.png").stat().st_size > 0
    assert "| outliers 0.05 | posit_ransac | " in (tmp_path / "table.md").read_text()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "running the 0 missing" in again.stdout
