"""Every command in the README is run here (or by CI: `make test`), so the README cannot rot.

- the Python examples are the files they name, verbatim;
- each `crs-pbvs ...` line of a bash block runs and exits 0 (in a scratch folder holding the reference bag);
- each node line starts, its node appears on the ROS graph, and it exits 0 on SIGINT;
- the estimator-swap example is accepted by a live pose_estimator and a wrong name is rejected with the list;
- `make run` produces a converged run.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.context import Context

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BIN = Path(sys.executable).parent
#: Deadlines: a node's start (imports alone can take 25 s on a loaded two-core machine) and a signalled
#: process's exit. They only bound how long a failure takes to show; every wait ends at its condition.
START_S = 120.0
EXIT_S = 60.0


def code_blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.S)


def bash_lines() -> list[str]:
    lines = []
    for block in code_blocks("bash"):
        for line in block.splitlines():
            command = line.split("  #")[0].strip()
            if command:
                lines.append(command)
    return lines


def test_python_examples_are_the_files_they_name() -> None:
    examples = re.findall(r"<!-- example: (\S+) -->\n```python\n(.*?)```", README, flags=re.S)
    assert len(examples) >= 2
    for path, text in examples:
        assert (ROOT / path).read_text(encoding="utf-8") == text, f"README block differs from {path}"


def test_every_bash_line_is_covered_by_a_test_below() -> None:
    covered = (
        "make ",
        "crs-pbvs ",
        "python scripts/examples/set_estimator.py",
        "python scripts/examples/load_sweep.py",
        "dask scheduler ",
        "dask worker ",
        "robot_sim_node",
        "vision_sim_node",
        "pose_estimator_node",
        "pbvs_controller_node",
        "bag_recorder_node",
        "scene_node",
        "foxglove_bridge_node",
    )
    for line in bash_lines():
        assert line.startswith(covered), f"README command not run by any test: {line}"
    assert {"make run", "make test"} <= set(bash_lines())


@pytest.fixture
def scratch(tmp_path: Path) -> Path:
    (tmp_path / "bags").mkdir()
    shutil.copytree(ROOT / "bags" / "reference", tmp_path / "bags" / "reference")
    (tmp_path / "scripts" / "examples").mkdir(parents=True)
    for example in (ROOT / "scripts" / "examples").glob("*sweep*"):  # sweep files and the pandas example
        shutil.copy(example, tmp_path / "scripts" / "examples" / example.name)
    return tmp_path


def _env() -> dict[str, str]:
    env = os.environ.copy()
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    return env


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(900)  # a README sweep runs a few full cases; on a shared machine that can take minutes
@pytest.mark.parametrize(
    "line", [line for line in bash_lines() if line.startswith("crs-pbvs ") and "--scheduler" not in line]
)
def test_crs_pbvs_lines_run(line: str, scratch: Path) -> None:
    words = [w.replace("/tmp/", f"{scratch}/") for w in shlex.split(line)]
    done = subprocess.run(words, cwd=scratch, env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{line}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"


def _wait_for_node(context: Context, name: str, timeout: float) -> bool:
    node = rclpy.create_node("readme_probe", context=context)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if name in node.get_node_names():
                return True
            time.sleep(0.05)
        return False
    finally:
        node.destroy_node()


@pytest.fixture
def ros_context():
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize("line", [line for line in bash_lines() if "_node --ros-args" in line])
def test_node_lines_start_and_exit_cleanly_on_sigint(line: str, scratch: Path, ros_context: Context) -> None:
    subprocess.run([str(BIN / "crs-pbvs"), "params", "-o", str(scratch / "pbvs_params.yaml")], check=True, env=_env())
    words = [w.replace("/tmp/", f"{scratch}/") for w in shlex.split(line)]
    # A unique node name (appended remap), so that a node of an earlier test still known to DDS discovery
    # cannot be mistaken for this one while this process is still starting.
    node_name = f"readme_{words[0].removesuffix('_node')}_{os.getpid()}_{time.monotonic_ns()}"
    words += ["-r", f"__node:={node_name}"]
    proc = subprocess.Popen(words, cwd=scratch, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert _wait_for_node(ros_context, node_name, START_S), f"{node_name} never appeared: {line}"
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=EXIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, f"{line}\n{out[-3000:]}"
    assert "Traceback" not in out


@pytest.mark.slow
@pytest.mark.ros
def test_estimator_swap_example_against_a_live_node(scratch: Path) -> None:
    proc = subprocess.Popen(
        [str(BIN / "pose_estimator_node")], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        script = str(ROOT / "scripts" / "examples" / "set_estimator.py")
        ok = subprocess.run(
            [sys.executable, script, "ekf", "--timeout", str(START_S)],
            env=_env(), capture_output=True, text=True, timeout=2 * START_S,
        )  # fmt: skip
        assert ok.returncode == 0, ok.stdout + ok.stderr
        assert "estimator = ekf" in ok.stdout
        bad = subprocess.run(
            [sys.executable, script, "kalman", "--timeout", str(START_S)],
            env=_env(),
            capture_output=True,
            text=True,
            timeout=2 * START_S,
        )
        assert bad.returncode == 1
        assert "rejected" in bad.stderr and all(n in bad.stderr for n in ("posit", "posit_refined", "epnp", "ekf"))
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=EXIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0


@pytest.mark.slow
@pytest.mark.ros
def test_make_run(scratch: Path) -> None:
    done = subprocess.run(
        ["make", "-C", str(ROOT), "run", f"ARGS=--out {scratch}/bags --name make_run"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "converged                          yes" in done.stdout
    assert (scratch / "bags" / "make_run" / "metadata.yaml").is_file()
    assert (scratch / "bags" / "make_run_figures" / "overview.png").is_file()


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(1200)
def test_cluster_lines_run_and_the_pandas_example_reads_the_results(scratch: Path, dask_servers: Any) -> None:
    """The README's scheduler and worker lines on 127.0.0.1 (a free port for 8786), its sweep against them,
    and the pandas example on the results; the servers are stopped at the end."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = str(s.getsockname()[1])
    lines = [line.replace("8786", port).replace("/tmp/", f"{scratch}/") for line in bash_lines()]
    servers = [line for line in lines if line.startswith(("dask scheduler ", "dask worker "))]
    sweeps = [line for line in lines if line.startswith("crs-pbvs ") and "--scheduler" in line]
    loads = [line for line in lines if line.startswith("python scripts/examples/load_sweep.py")]
    assert [w.split()[1] for w in servers] == ["scheduler", "worker"] and len(sweeps) == 1 and len(loads) == 1
    with dask_servers(scratch / "dask.log", _env(), cwd=scratch) as cluster:
        for line in servers:
            words = shlex.split(line)
            cluster.start([str(BIN / words[0]), *words[1:]])
        cluster.wait_for_workers(f"tcp://127.0.0.1:{port}", 2)
        done = subprocess.run(shlex.split(sweeps[0]), cwd=scratch, env=_env(), capture_output=True, text=True,
                              timeout=900)  # fmt: skip
        assert done.returncode == 0, f"{sweeps[0]}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    words = shlex.split(loads[0])
    shown = subprocess.run([sys.executable, *words[1:]], cwd=scratch, env=_env(), capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert shown.returncode == 0, shown.stderr
    assert "posit" in shown.stdout and "ekf" in shown.stdout and "converged" in shown.stdout
