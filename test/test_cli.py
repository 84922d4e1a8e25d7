"""The crs-pbvs command line: the README's run command end to end, plots from a bag, one-line errors."""

import contextlib
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crs_pbvs import cli
from crs_pbvs.experiment.rundata import load_run_data

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_BAG = ROOT / "bags" / "reference"
INTEROP_BAG = ROOT.parent / "shared" / "interop" / "rosbag2_jazzy_topics_and_service_events.mcap"
CRS_PBVS = Path(sys.executable).with_name("crs-pbvs")


def run_cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(CRS_PBVS), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=os.environ.copy()
    )


@pytest.mark.slow  # the whole 20 s scenario through `crs-pbvs run` in a subprocess, bag and 8 figures: CI
@pytest.mark.ros
def test_run_records_plots_and_summarises_a_converged_run(tmp_path):
    done = run_cli("run", "--out", str(tmp_path), "--name", "r", cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "converged                          yes" in done.stdout
    assert (tmp_path / "r" / "metadata.yaml").is_file() and (tmp_path / "r" / "r_0.mcap").is_file()
    pngs = sorted(p.name for p in (tmp_path / "r_figures").glob("*.png"))
    assert "overview.png" in pngs and "pose_vs_desired.png" in pngs and len(pngs) == 8
    data = load_run_data(tmp_path / "r")
    final = np.linalg.norm(data.error[-1, :3])
    assert final < 0.0005 and np.linalg.norm(data.error[0, :3]) > 0.1  # the error went from ~0.2 m to < 0.5 mm


@pytest.fixture(scope="module")
def reference_plot(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, list[str], Path]:
    """``crs-pbvs plot`` of the reference bag, run once for the module (8 figures cost ~12 CPU-s): the exit code,
    the lines it printed (the written figures, in order) and the output folder."""
    out = tmp_path_factory.mktemp("reference_plot") / "figs"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = cli.main(["plot", str(REFERENCE_BAG), "--out", str(out)])
    return code, printed.getvalue().splitlines(), out


def test_reference_bag_data_is_a_converging_run(reference_plot):
    data = load_run_data(REFERENCE_BAG)
    from crs_pbvs.bag.reader import open_bag

    with open_bag(REFERENCE_BAG) as reader:  # every bag names the scenario and the software that made it
        assert reader.custom_data is not None and reader.custom_data["software_version"].startswith("crs_pbvs ")
        assert "initial_joint_positions" in reader.custom_data["scenario"]
    assert len(data.t_error) > 100 and data.features.shape[1:] == (8, 2) and data.q.shape[1] == 5
    assert data.T_desired is not None
    norms = np.linalg.norm(data.error[:, :3], axis=1)
    assert norms[-1] < 0.0005 < 0.1 < norms[0]
    # the estimate tracks the truth (noise-free POSIT) and the last true pose is the desired one
    np.testing.assert_allclose(data.T_estimate[-1], data.T_true[-1], atol=1e-5)
    np.testing.assert_allclose(data.T_true[-1][:3, 3], data.T_desired[:3, 3], atol=1e-3)
    # its figures (make_figures of this data, as the plot command writes them: the module's one plot run)
    code, printed, _ = reference_plot
    written = [Path(line) for line in printed]
    assert code == 0 and [p.name for p in written][-1] == "overview.png"
    assert all(p.stat().st_size > 10_000 for p in written)


def test_plot_command_writes_the_figures_of_a_bag(reference_plot):
    code, printed, out = reference_plot
    assert code == 0
    assert len(list(out.glob("*.png"))) == 8
    assert "overview.png" in "\n".join(printed)


def test_info_prints_what_ros2_bag_info_prints(capsys):
    assert cli.main(["info", str(REFERENCE_BAG)]) == 0
    out = capsys.readouterr().out
    assert "Messages:" in out and "/camera/features" in out and "geometry_msgs/msg/PolygonStamped" in out


@pytest.mark.skipif(not INTEROP_BAG.exists(), reason="shared/interop bag not beside the repository")
def test_info_reads_a_bag_written_by_rosbag2(capsys):
    assert cli.main(["info", str(INTEROP_BAG)]) == 0
    out = capsys.readouterr().out
    assert "/test_topic1" in out and "test_msgs/msg/Strings" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--estimator", "kalman"], "estimator: expected one of posit, posit_refined, epnp, ekf"),
        (["run", "no_such_scenario.yaml"], "no_such_scenario.yaml: cannot read the scenario file"),
        (["info", "no_such_bag"], "no_such_bag"),
        (["plot", "/etc/hostname"], "not an MCAP file"),
        (["sweep", "--runs", "2", "--estimators", "posit,foo"], "--estimators: expected names from"),
    ],
)
def test_user_errors_are_one_line_with_exit_code_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("crs-pbvs: error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_corrupt_bag_is_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.mcap"
    data = (REFERENCE_BAG / "reference_0.mcap").read_bytes()
    bad.write_bytes(data[:1000] + b"\x00" * 5000)
    done = run_cli("info", str(bad), cwd=tmp_path)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr and str(bad) in done.stderr and done.stderr.count("\n") == 1


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize("estimator", ["posit", "posit_refined", "epnp", "ekf"])
def test_run_converges_with_each_estimator_and_one_pixel_of_noise(estimator, tmp_path):
    done = run_cli(
        "run",
        "--estimator",
        estimator,
        "--pixel-noise",
        "1",
        "--out",
        str(tmp_path),
        "--name",
        "n",
        "--no-plots",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert f"({estimator}, 601 frames, 0 failed)" in done.stdout


@pytest.mark.slow
@pytest.mark.ros
def test_sweep_counts_and_explains_failures(tmp_path):
    short = tmp_path / "short.yaml"
    short.write_text("duration: 2.0\n")  # far too short to converge: every run must fail, with its reason
    done = run_cli("sweep", "--scenario", str(short), "--runs", "2", "--jobs", "2", "--out", "s", cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.count("FAILED (too slow for the scenario duration)") == 2
    assert "0/2" in done.stdout and "too slow for the scenario duration: 2" in done.stdout


@pytest.mark.ros
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_run_stopped_by_a_signal_leaves_a_closed_bag(signum, tmp_path):
    proc = subprocess.Popen(
        [str(CRS_PBVS), "run", "--out", str(tmp_path), "--name", "cut"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # wait for the first progress line past t = 1 s: the run is under way
            if line.startswith("t = ") and float(line.split()[2]) >= 1.0:
                break
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == cli.EXIT_INTERRUPTED, err
    assert "interrupted at t = " in err and "Traceback" not in err
    from crs_pbvs.bag.reader import open_bag

    with open_bag(tmp_path / "cut") as reader:  # metadata.yaml written, counts checked against the file
        assert reader.message_counts["/joint_states"] >= 100
        assert sum(1 for _ in reader.messages(["/pbvs/error"])) == reader.message_counts["/pbvs/error"]


def _cut_bag(source: Path, dest: Path, seconds: float) -> dict[str, int]:
    """The first ``seconds`` of bag ``source`` (every topic, its QoS and custom data) as bag ``dest``; returns its
    per-topic counts."""
    from crs_pbvs.bag.reader import open_bag
    from crs_pbvs.bag.writer import BagWriter

    with open_bag(source) as reader:
        with BagWriter(dest, custom_data=reader.custom_data, fsync=False) as writer:
            for topic, type_name in reader.topics.items():
                writer.add_topic(topic, type_name, reader.topic_metadata[topic].offered_qos_profiles)
            for raw in reader.messages(end_ns=reader.start_ns + round(seconds * 1e9)):
                writer.write(raw.topic, raw.data, raw.log_time_ns, raw.publish_time_ns)
            return writer.message_counts


def test_compare_reestimates_the_reference_bag_with_posit_ransac(tmp_path, capfd):
    """`crs-pbvs compare` takes the new estimator names (posit_ransac) next to the others: one row each.

    On the first 4 s of the reference bag (120 images; the whole bag's 601 cost ~15 CPU-s with three estimators):
    none of the assertions needs the converged end. In this process (no second interpreter start-up); ``capfd``,
    not ``capsys``: rclpy's EventsExecutor enables faulthandler, which needs a real stderr descriptor."""
    bag = tmp_path / "reference_4s"
    counts = _cut_bag(REFERENCE_BAG, bag, 4.0)
    out = tmp_path / "cmp"
    assert cli.main(["compare", str(bag), "--estimators", "posit,posit_ransac,ekf", "--out", str(out)]) == 0
    stdout = capfd.readouterr().out
    rows = {line.split()[0]: line.split() for line in stdout.splitlines() if line.split()}
    for name in ("posit", "posit_ransac", "ekf"):
        assert name in rows and int(rows[name][2]) == 0  # a row per estimator, no failures
    # every recorded image re-estimated
    assert int(rows["posit_ransac"][1]) == int(rows["posit"][1]) == counts["/camera/features"] > 100
    # noise-free reference bag: posit_ransac (every point an inlier) is as exact as posit
    assert float(rows["posit_ransac"][4]) < 0.01 and float(rows["posit_ransac"][5]) < 0.01
    assert (tmp_path / "cmp_errors.png").stat().st_size > 0
    bad = cli.main(["compare", str(bag), "--estimators", "posit,ransac", "--out", str(tmp_path / "x")])
    assert bad == 2 and "posit_ransac" in capfd.readouterr().err  # unknown name: the valid names listed
