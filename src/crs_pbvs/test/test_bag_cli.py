"""The bag command line: ``info`` prints what ``ros2 bag info`` prints, ``repair`` recovers a cut file, and a
truncated, corrupt or non-bag file gives one line naming the file, exit code 2, no traceback (also from the
player node's console script)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crs_pbvs.bag.cdr import serialize
from crs_pbvs.bag.cli import main
from crs_pbvs.bag.testing import sample_message
from crs_pbvs.bag.writer import BagWriter


def small_bag(path: Path, n: int = 40) -> Path:
    rng = np.random.default_rng(1)
    with BagWriter(path, chunk_size=1024) as w:
        w.add_topic("/pbvs/error", "geometry_msgs/msg/TwistStamped")
        for i in range(n):
            w.write(
                "/pbvs/error",
                serialize(sample_message("/pbvs/error", i, rng), "geometry_msgs/msg/TwistStamped"),
                10 * i,
            )
    return path


def test_info_and_repair_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = small_bag(tmp_path / "b")
    assert main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert (
        "Messages:          40" in out
        and "Topic: /pbvs/error | Type: geometry_msgs/msg/TwistStamped | Count: 40" in out
    )
    data = (bag / "b_0.mcap").read_bytes()
    (bag / "b_0.mcap").write_bytes(data[: len(data) // 2])
    assert main(["info", str(bag)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "b_0.mcap: incomplete MCAP file" in err[0]
    assert main(["repair", str(bag)]) == 0
    assert "recovered" in capsys.readouterr().out
    assert main(["info", str(bag)]) == 0
    assert "Messages:" in capsys.readouterr().out


@pytest.mark.parametrize(
    "command", [["-m", "crs_pbvs.bag.cli", "info"], ["-m", "crs_pbvs.bag.cli", "play"], ["player"]]
)
def test_bad_files_give_one_line_and_no_traceback(tmp_path: Path, command: list[str]) -> None:
    good = (small_bag(tmp_path / "g") / "g_0.mcap").read_bytes()
    corrupt = bytearray(good)
    corrupt[200] ^= 0xFF  # inside the first chunk: its CRC fails when it is read
    files = {"text.mcap": b"just text\n", "cut.mcap": good[:700], "corrupt.mcap": bytes(corrupt)}
    for name, data in files.items():
        path = tmp_path / name
        path.write_bytes(data)
        if command == ["player"]:
            args = [str(Path(sys.executable).with_name("bag_player_node")), "--ros-args", "-p", f"bag:={path}"]
        else:
            args = [sys.executable, *command, str(path)] + (["--rate", "inf"] if command[-1] == "play" else [])
        proc = subprocess.run(args, capture_output=True, text=True, timeout=60)
        if name == "corrupt.mcap" and command[-1] == "info":
            assert proc.returncode == 0  # info reads only the summary, as ros2 bag info does
            continue
        lines = [line for line in (proc.stderr + proc.stdout).splitlines() if "error" in line.lower()]
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr + proc.stdout
        assert len(lines) == 1 and str(path) in lines[0], proc.stderr
