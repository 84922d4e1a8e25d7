"""The graph benchmarks run (on small sizes) and report what they measured; speed itself is not asserted."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
#: the hops of a frame that ``bench_latency.py --trace`` names
HOPS = ("probe -> camera DDS", "camera executor", "camera callback", "camera -> estimator DDS", "estimator executor",
        "estimator callback", "estimator -> probe DDS", "probe executor", "probe callback", "probe -> controller DDS",
        "controller executor", "controller callback", "controller -> probe DDS", "probe executor (command)")

pytestmark = [pytest.mark.slow, pytest.mark.ros]


def run(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True, text=True, timeout=600)


def test_executor_benchmark_compares_both_executors_on_the_same_messages():
    done = run("bench_executor.py", "--duration", "0.5", "--repeat", "1")
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout.lower()
    assert "events" in out and "single" in out


def test_recorder_benchmark_checks_every_message_is_in_the_bag():
    # a generous limit: on two tiny runs the ratio is noise; the check that matters here is the bag content
    done = run("bench_recorder.py", "--duration", "0.5", "--repeat", "1", "--limit", "10")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "MISMATCH" not in done.stderr and "tap overhead" in done.stdout


def test_sweep_benchmark_reports_its_efficiency(tmp_path):
    out = tmp_path / "bench_sweep.txt"
    done = run("bench_sweep.py", "--cases", "4", "--workers", "2", "--duration", "0.2", "--limit", "0",
               "--out", str(out))  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "efficiency" in done.stdout and out.read_text() in done.stdout + "\n"


def test_bridge_benchmark_runs_every_mode_against_the_same_run_baseline():
    # a generous limit: on one tiny run per mode the ratio is noise; the modes and the report are checked
    done = run("bench_bridge.py", "--duration", "0.3", "--repeat", "1", "--limit", "10")
    assert done.returncode == 0, done.stdout + done.stderr
    for mode in ("baseline", "tap", "node"):
        assert f"{mode}:" in done.stdout
    assert "overhead vs the same-run baseline" in done.stdout


def test_cores_benchmark_reports_every_target_in_epnp_units(tmp_path):
    out = tmp_path / "cores.md"
    done = run("bench_cores.py", "--quick", "--out", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    table = out.read_text()
    for case in ("forward_kinematics(q) + jacobian(q)", "thetau_values", "PBVSController.step", "posit(P, uv, camera)",
                 "PoseEKF.update", "run_closed_loop"):
        assert case in table
    assert table.count("<= ") == 6 and "EPnP unit in this run" in table


def test_graph_benchmark_compares_the_graph_with_its_floor_in_one_run(tmp_path):
    out = tmp_path / "graph.md"
    done = run("bench_graph.py", "--duration", "0.5", "--rounds", "1", "--out", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    table = out.read_text()
    assert "graph / (floor + loop)" in table and "graph+bag / graph" in table
    assert "deliveries" in table and "| floor |" in table


def test_latency_benchmark_reports_both_chains_from_one_run(tmp_path):
    # a generous limit: on 100 frames the p99 is noise. On a loaded machine the graph may drop frames: then the
    # script must say so and exit 1, with the same count in the report; the report's fields are checked either way
    out = tmp_path / "latency.json"
    done = run("bench_latency.py", "--frames", "100", "--block", "50", "--rate", "50", "--limit", "100",
               "--out", str(out))  # fmt: skip
    report = json.loads(out.read_text())
    g = report["graph"]
    if g["dropped"]:
        assert done.returncode == 1, done.stdout + done.stderr
        assert f"FAIL: the graph dropped {g['dropped']} of 100 frames at 50 Hz" in done.stderr
    elif report["relay"]["dropped"]:  # the floor itself lost frames: the ratio is no measure
        assert done.returncode == 3, done.stdout + done.stderr
        assert "INVALID: the relay chain dropped" in done.stderr and "NOT A MEASURE" in done.stdout
    else:
        assert done.returncode == 0, done.stdout + done.stderr
    for chain in ("graph", "relay"):
        s = report[chain]
        assert s["frames"] == 100 and s["answered"] + s["dropped"] == 100
        assert 0 < s["estimate_p50_ms"] <= s["estimate_p99_ms"] <= s["estimate_max_ms"]
        assert 0 < s["p50_ms"] <= s["p99_ms"] <= s["max_ms"]
        assert f"{chain}: p50 {s['p50_ms']:.2f} ms  p99 {s['p99_ms']:.2f} ms" in done.stdout
    assert report["p99_ratio"] == g["p99_ms"] / report["relay"]["p99_ms"] and report["rate_hz"] == 50
    # stale: a joint state that overtook its estimate (a race under load); the relay has no /pbvs/error to check
    assert 0 <= g["stale"] <= g["answered"] and report["relay"]["stale"] == 0
    assert set(report["exit_codes"].values()) == {0}
    if sys.platform.startswith("linux"):  # each process's CPU over the measured blocks, from /proc
        cpu = report["cpu_ms_per_frame"]
        assert set(cpu) == {"vision_sim", "pose_estimator", "pbvs_controller", "relay_1", "relay_2", "relay_3"}
        assert all(v > 0 for v in cpu.values()) and "CPU per frame: graph" in done.stdout
    assert "p99 ratio graph / relay" in done.stdout and len(report["load_average"]) == 3


def test_latency_benchmark_profiles_each_process_over_the_measured_blocks_only(tmp_path):
    # --cprofile: every chain process under cProfile (its main thread's CPU), switched on and off by the probe's
    # marks around the measured blocks, so each node callback is counted once per measured frame at most (the
    # warm-up blocks, 20+ frames per chain, are not in it); plus each process's CPU split by thread from /proc
    import pstats

    out, prof = tmp_path / "latency.json", tmp_path / "prof"
    done = run("bench_latency.py", "--frames", "100", "--block", "50", "--rate", "50", "--limit", "1000",
               "--out", str(out), "--cprofile", str(prof), "--cprofile-top", "5",
               "--probe-executor", "lean")  # fmt: skip
    report = json.loads(out.read_text())
    assert set(report["exit_codes"].values()) == {0}, done.stdout + done.stderr
    assert report["probe_executor"] == "lean" and report["graph"]["answered"] > 0 and report["relay"]["answered"] > 0
    callbacks = {"vision_sim": "_on_camera_pose", "pose_estimator": "_on_features",
                 "pbvs_controller": "_on_joint_state", "relay_1": "on_message", "relay_2": "on_message",
                 "relay_3": "on_joint_state"}  # fmt: skip
    for name, callback in callbacks.items():
        stats = pstats.Stats(str(prof / f"{name}.prof")).stats  # type: ignore[attr-defined]
        calls = sum(v[1] for (_, _, func), v in stats.items() if func == callback)
        answered = report["graph" if name[0] != "r" else "relay"]["answered"]
        assert answered - 5 <= calls <= 100, (name, calls, answered)  # dropped frames never reach the later stages
        assert f"--- {name}: main thread" in done.stdout
    if sys.platform.startswith("linux"):
        cpu, threads = report["cpu_ms_per_frame"], report["thread_cpu_ms_per_frame"]
        assert set(threads) == set(cpu) == set(callbacks)
        for name, (main, other) in threads.items():  # the live threads' ticks: about the process's (tick rounding)
            assert main > 0 and other >= 0 and main + other <= 1.1 * cpu[name] + 0.5, (name, main, other, cpu[name])
        assert "of which main thread" in done.stdout


def bench_latency_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_latency", SCRIPTS / "bench_latency.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bench_latency", module)  # its dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module


def test_latency_commands_are_matched_to_frames_within_their_block():
    # commands have no header: they are matched to joint states by order, and a command lost in one block (here
    # the warm-up's second frame) must not shift the frames of later blocks onto other frames' commands (it did:
    # each later block's last frame was paired with the next block's first command, a "stall" of a block period)
    chain = bench_latency_module().Chain("graph", "")
    ms = 1_000_000

    def block(stamps, arrivals):
        js_first, cmd_first = len(chain.js_order), len(chain.commands)
        for s in stamps:
            chain.estimates[s] = s + 3 * ms  # the estimate's arrival, just before its joint state is sent
            chain.js_order.append(s)
        chain.commands.extend(arrivals)
        chain.blocks.append((js_first, len(chain.js_order), cmd_first, len(chain.commands)))

    block([0, 10 * ms, 20 * ms], [5 * ms, 25 * ms])  # frame 10 ms lost: frame 20 ms paired with the order's 2nd
    # a late command of block 1 (arrived before block 2's first joint state was sent) is not block 2's
    block([3000 * ms, 3010 * ms], [2999 * ms, 3005 * ms, 3015 * ms])
    got = chain.command_arrivals()
    assert got == {0: 5 * ms, 10 * ms: 25 * ms, 3000 * ms: 3005 * ms, 3010 * ms: 3015 * ms}
    assert 20 * ms not in got  # the block's loss is counted in that block (dropped), its last frame


def test_latency_trace_records_every_hop_of_every_answered_frame(tmp_path):
    # --trace: each process records its publishes and takes (with DDS's source and reception timestamps); with
    # --stall-ms 0 every frame is reported, split into its 14 hops: a frame whose command came must have a record
    # of every hop (only a dropped frame may lack some), and each process's trace file is written when it stops
    import ast

    out, trace = tmp_path / "latency.json", tmp_path / "trace"
    done = run("bench_latency.py", "--frames", "100", "--block", "50", "--rate", "50", "--limit", "1000",
               "--out", str(out), "--trace", str(trace), "--stall-ms", "0", "--probe-executor", "lean")  # fmt: skip
    report = json.loads(out.read_text())
    assert set(report["exit_codes"].values()) == {0}, done.stdout + done.stderr
    names = {"probe", "vision_sim", "pose_estimator", "pbvs_controller", "relay_1", "relay_2", "relay_3"}
    assert {p.stem for p in trace.glob("*.json")} == names
    for name in names:
        recorded = json.loads((trace / f"{name}.json").read_text())
        assert recorded["takes"] and recorded["publishes"] and recorded["rusage"]["minor_faults"] > 0, name
    worst = [ast.literal_eval(line.split(": ", 1)[1]) for line in done.stdout.splitlines()
             if line.strip().startswith("the hop that took the most")]  # fmt: skip
    assert len(worst) == 2, done.stdout
    for chain, hops in zip(("graph", "relay"), worst, strict=True):
        assert sum(hops.values()) == 100 and set(hops) <= {*HOPS, *(h for h in hops if "no record" in h)}
        assert sum(n for h, n in hops.items() if "no record" in h) <= report[chain]["dropped"], (chain, hops)
    lines = [line for line in done.stdout.splitlines() if line.strip().startswith("frame ")]
    assert lines and all(len(line.split("hops (ms): ")[1].split(", ")) == 14 for line in lines)
    # the per-hop table: every hop of every answered frame, in both chains; a hop's p50 is at most its p99, and the
    # hops of a frame add up to its path (the median path is no longer than the sum of the hops' p99, plus the
    # probe's own bookkeeping around its publish and take)
    for chain in ("graph", "relay"):
        traced = report["trace"][chain]
        assert set(traced["hops"]) == set(HOPS), chain
        answered, frames = report[chain]["answered"], report[chain]["frames"]
        assert all(answered <= h["frames"] <= frames for h in traced["hops"].values()), (chain, traced)
        assert all(0 <= h["p50_ms"] <= h["p99_ms"] for h in traced["hops"].values()), (chain, traced)
        assert report[chain]["p50_ms"] <= sum(h["p99_ms"] for h in traced["hops"].values()) + 1.0
        first, both = traced["estimate_to_probe_first"]
        assert answered <= both <= frames and 0 <= first <= both, (chain, traced["estimate_to_probe_first"], answered)


def test_latency_profile_splits_each_callback_at_its_critical_publish():
    # --profile: each stage's callback timed in-process, with its critical path (entry to the publish the next hop
    # waits for) split out: measured on every case (a publish that never came would print nan), and within the call
    import re

    done = run("bench_latency.py", "--profile", "50")
    assert done.returncode == 0, done.stdout + done.stderr
    rows = re.findall(r"^  (\S.*?)\s+([\d.]+) us .*critical path\s+([\d.]+|nan) us\)$", done.stdout, re.MULTILINE)
    assert [name for name, _, _ in rows] == ["relay stage 1 (baseline)", "vision_sim _on_camera_pose",
                                             "pose_estimator _on_features",
                                             "pbvs_controller _on_estimate + _on_joint_state"], done.stdout  # fmt: skip
    assert all(0 < float(critical) < float(total) for _, total, critical in rows), rows


def test_latency_trace_needs_the_lean_probe():
    done = run("bench_latency.py", "--trace", "/nonexistent", "--probe-executor", "events")
    assert done.returncode == 2 and "--trace: expected --probe-executor lean, got events" in done.stderr


def _children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (Linux: /proc/PID/task/*/children)."""
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return found


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process tree from /proc")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_latency_benchmark_stopped_by_a_signal_stops_its_chain_processes(signum):
    """SIGTERM or SIGINT while the chains run: the script exits and none of its six chain processes is left."""
    proc = subprocess.Popen([sys.executable, str(SCRIPTS / "bench_latency.py"), "--frames", "100000", "--rate", "50"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while len(children) < 6:  # the three nodes and the three relay stages
            assert proc.poll() is None and time.monotonic() < deadline, f"children {children}"
            time.sleep(0.2)
            children = _children(proc.pid)
        time.sleep(3.0)  # into the probe's run (its context made, warm-up blocks under way): any moment will do
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=90)
        left = {pid for pid in children if _running(pid)}
        assert not left, f"chain processes left running: {left}\n{out[-2000:]}"
        assert proc.returncode != 0, out[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in children:  # a failed run leaves nothing behind either
            if _running(pid):
                os.kill(pid, signal.SIGKILL)
