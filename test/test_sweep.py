"""`crs-pbvs sweep` on Dask: a real scheduler and workers on 127.0.0.1 give the local results bit for bit, a
SIGKILLed worker loses only its attempt, Ctrl-C keeps the finished cases and a rerun finishes the rest,
and a wrong cluster or sweep file is a one-line error with exit code 2.

The servers are started by the tests (``dask scheduler`` / ``dask worker`` of this environment) and
stopped by them; sweep workers take ROS domains 43-49 (``CRS_SWEEP_DOMAIN_BASE``/``_COUNT``).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from crs_pbvs import cli
from crs_pbvs.experiment.sweep_results import RUN_COLUMNS

BIN = Path(sys.executable).parent
CRS_PBVS = BIN / "crs-pbvs"
DASK = BIN / "dask"

# A tiny grid: 0.5 s of simulated time per case, 2 estimators x 2 noise levels x 2 start poses.
TINY = """\
scenario: {duration: 0.5}
seed: 3
starts: 2
axes:
  estimator: [epnp, ekf]
  pixel_noise: [0.0, 1.0]
"""


def _env(**extra: str) -> dict[str, str]:
    env = os.environ.copy()
    env.update(CRS_SWEEP_DOMAIN_BASE="43", CRS_SWEEP_DOMAIN_COUNT="7", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.update(extra)
    return env


def _sweep(*args: str, cwd: Path, env: dict[str, str] | None = None, timeout: float = 600):
    return subprocess.run(
        [str(CRS_PBVS), "sweep", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env or _env()
    )


def _wait(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@contextmanager
def dask_cluster(
    dask_servers: Any, tmp_path: Path, workers: int, env: dict[str, str] | None = None
) -> Iterator[tuple[str, list]]:
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes (no nanny, one thread) on 127.0.0.1."""
    scheduler_file = tmp_path / "scheduler.json"
    with dask_servers(tmp_path / "dask.log", env or _env()) as servers:
        servers.start([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                       "--scheduler-file", str(scheduler_file)])  # fmt: skip
        _wait(lambda: scheduler_file.exists() and scheduler_file.stat().st_size > 0, 120, "the scheduler file")
        address = json.loads(scheduler_file.read_text())["address"]
        for i in range(workers):
            servers.start([str(DASK), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                           "--host", "127.0.0.1", "--name", f"w{i}"])  # fmt: skip
        servers.wait_for_workers(address, workers)
        yield address, servers.procs


def _rows(folder: Path) -> list[dict]:
    return pq.read_table(folder / "results.parquet").to_pylist()


def _bits(value):
    """Floats as their IEEE bits (lists element-wise), so that equality is bit equality (NaN included)."""
    if isinstance(value, float):
        return np.float64(value).view(np.uint64).item()
    if isinstance(value, list):
        return [_bits(v) for v in value]
    return value


def _case_data(rows: list[dict]) -> dict[int, dict]:
    return {r["case"]: {k: _bits(v) for k, v in r.items() if k not in RUN_COLUMNS} for r in rows}


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(1200)  # several sweeps of tiny cases; minutes on a loaded shared machine
def test_a_cluster_of_two_workers_gives_the_local_results_bit_for_bit_and_bags_on_request(tmp_path, dask_servers):
    (tmp_path / "tiny.yaml").write_text(TINY)
    local = _sweep("tiny.yaml", "--out", "local", "--jobs", "2", cwd=tmp_path)
    assert local.returncode == 0, local.stdout[-3000:] + local.stderr[-3000:]
    with dask_cluster(dask_servers, tmp_path, 2) as (address, _):
        remote = _sweep("tiny.yaml", "--out", "remote", "--scheduler", address, "--bags", cwd=tmp_path)
    assert remote.returncode == 0, remote.stdout[-3000:] + remote.stderr[-3000:]
    a, b = _rows(tmp_path / "local"), _rows(tmp_path / "remote")
    assert sorted(r["case"] for r in a) == sorted(r["case"] for r in b) == list(range(8))
    assert _case_data(a) == _case_data(b)
    # the cases really differ (noise, estimator, start), and both remote workers ran some
    assert len({r["final_translation_error_m"] for r in a}) > 2
    assert {r["estimate_rms_translation_m"] > 0 for r in a if r["pixel_noise"] == 1.0} == {True}
    assert len({r["worker"] for r in b}) == 2 and {r["ros_domain"] for r in b} <= set(range(43, 50))
    assert "8 case(s) run" in remote.stdout and "estimator" in remote.stdout
    assert (tmp_path / "remote" / "figures" / "convergence_rate.png").stat().st_size > 10_000
    # --bags: one bag per case (recording does not change a single recorded float, checked above)
    assert all(r["bag"] is None for r in a)
    bags = {r["case"]: Path(r["bag"]) for r in b}
    assert bags == {i: (tmp_path / "remote" / "bags" / f"case_{i:06d}").resolve() for i in range(8)}
    assert all((bag / "metadata.yaml").is_file() for bag in bags.values())


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(1200)  # several sweeps of tiny cases; minutes on a loaded shared machine
def test_a_worker_killed_mid_case_loses_only_that_attempt(tmp_path, dask_servers):
    (tmp_path / "tiny.yaml").write_text(TINY.replace("duration: 0.5", "duration: 1.5"))
    from distributed import Client

    with dask_cluster(dask_servers, tmp_path, 2) as (address, _), Client(address, timeout=60) as client:
        sweep = subprocess.Popen(
            [str(CRS_PBVS), "sweep", "tiny.yaml", "--out", "out", "--scheduler", address],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
        )  # fmt: skip
        try:
            pids = client.run(os.getpid)
            running: dict[str, list[str]] = {}

            def a_case_is_running() -> bool:
                running.update({w: [k for k in keys if k.startswith("crs-case-")] for w, keys in
                                client.processing().items()})  # fmt: skip
                return any(running.values())

            _wait(a_case_is_running, 300, "a case running on a worker")
            victim = next(w for w, keys in running.items() if keys)
            cut = {int(k.split("-")[2]) for k in running[victim]}
            os.kill(pids[victim], signal.SIGKILL)
            out, err = sweep.communicate(timeout=600)
        finally:
            if sweep.poll() is None:
                sweep.kill()
                sweep.wait()
    assert sweep.returncode == 0, out[-3000:] + err[-3000:]
    rows = _rows(tmp_path / "out")
    assert sorted(r["case"] for r in rows) == list(range(8))  # every case exactly once
    by_case = {r["case"]: r for r in rows}
    assert all(by_case[i]["worker"] != victim for i in cut)  # what the dead worker held ran elsewhere
    assert "8 case(s) run" in out


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(1200)  # several sweeps of tiny cases; minutes on a loaded shared machine
def test_an_interrupted_local_sweep_keeps_its_cases_and_a_rerun_finishes_it(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    argv = [str(CRS_PBVS), "sweep", "tiny.yaml", "--out", "out", "--jobs", "2"]
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stdout is not None
        finished = 0
        for line in proc.stdout:  # one line per finished case when not on a terminal
            finished += " case " in line
            if finished == 2:
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == cli.EXIT_INTERRUPTED, err[-3000:]
    assert "interrupted with " in err and "run the same command again" in err and "Traceback" not in err
    first = _rows(tmp_path / "out")
    assert 2 <= len(first) < 8 and len({r["case"] for r in first}) == len(first)
    for pid in {r["pid"] for r in first}:  # the local cluster's workers are gone with it

        def gone(pid: int = pid) -> bool:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return True
            return False

        _wait(gone, 60, f"worker process {pid} to end")
    rerun = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=_env())
    assert rerun.returncode == 0, rerun.stdout[-3000:] + rerun.stderr[-3000:]
    assert f"{8 - len(first)} case(s) run, {len(first)} found in out" in rerun.stdout
    rows = _rows(tmp_path / "out")
    assert sorted(r["case"] for r in rows) == list(range(8))
    kept = {r["case"]: r for r in rows}
    assert all(kept[r["case"]] == r for r in first)  # the first run's rows untouched, to the bit
    again = _sweep("tiny.yaml", "--out", "out", "--jobs", "2", cwd=tmp_path)  # complete: nothing to run
    assert again.returncode == 0 and "0 case(s) run, 8 found in out" in again.stdout


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _one_line_error(done: subprocess.CompletedProcess[str], message: str) -> None:
    assert done.returncode == cli.EXIT_USAGE, done.stdout[-2000:] + done.stderr[-2000:]
    assert done.stderr.startswith("crs-pbvs: error: ") and message in done.stderr, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr


@pytest.mark.slow
def test_an_unreachable_scheduler_is_a_one_line_error(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    address = f"tcp://127.0.0.1:{_free_port()}"
    done = _sweep("tiny.yaml", "--out", "out", "--scheduler", address, "--connect-timeout", "2", cwd=tmp_path)
    _one_line_error(done, f"cannot reach the Dask scheduler at {address} within 2 s")
    assert not (tmp_path / "out" / "results.parquet").exists()


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(1200)  # several sweeps of tiny cases; minutes on a loaded shared machine
def test_a_worker_with_other_software_is_refused_before_any_case_runs(tmp_path, dask_servers):
    # The worker's environment has another crs_pbvs distribution first on its path (what a stale install on
    # another machine looks like to importlib.metadata).
    fake = tmp_path / "site" / "crs_pbvs-9.9.9.dist-info"
    fake.mkdir(parents=True)
    (fake / "METADATA").write_text("Metadata-Version: 2.1\nName: crs_pbvs\nVersion: 9.9.9\n")
    (tmp_path / "tiny.yaml").write_text(TINY)
    worker_env = _env(PYTHONPATH=str(tmp_path / "site"))
    with dask_cluster(dask_servers, tmp_path, 1, env=worker_env) as (address, _):
        done = _sweep("tiny.yaml", "--out", "out", "--scheduler", address, cwd=tmp_path)
    _one_line_error(done, "runs other software than this client: crs_pbvs 0.1.0 here, 9.9.9 there")
    assert not (tmp_path / "out" / "results.parquet").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("axes: [estimator]\n", "axes: expected a mapping of field name -> list of values"),
        ("axes:\n  estimator: [posit, kalman]\n", "estimator: expected one of posit, posit_refined, epnp, ekf"),
        ("starts: 2\naxes: {estimator: [posit]\n", "not valid YAML"),
        ("stars: 2\n", "unknown key(s) stars; valid keys: scenario, seed, starts, start_spread, axes"),
        ("duration: 2.0\n", "unknown key(s) duration; valid keys: scenario, seed, starts, start_spread, axes; "
                             "a scenario file? give it as --scenario FILE"),
    ],
)
def test_a_malformed_sweep_file_is_a_one_line_error(text, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.yaml").write_text(text)
    assert cli.main(["sweep", "bad.yaml", "--out", "out"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("crs-pbvs: error: bad.yaml: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_damaged_results_file_is_a_one_line_error_and_is_kept(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.yaml").write_text(TINY)
    from crs_pbvs.experiment.sweep_case import software_versions
    from crs_pbvs.experiment.sweep_grid import build_cases, load_sweep
    from crs_pbvs.experiment.sweep_results import ResultsStore

    spec = load_sweep(tmp_path / "tiny.yaml")
    ResultsStore(tmp_path / "out", spec, build_cases(spec), software_versions())  # the folder of this sweep
    (tmp_path / "out" / "results.parquet").write_bytes(b"PAR1 this is not parquet")
    assert cli.main(["sweep", "tiny.yaml", "--out", "out"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert "results.parquet: not a readable Parquet file" in err and err.count("\n") == 1
    assert (tmp_path / "out" / "results.parquet").read_bytes() == b"PAR1 this is not parquet"
