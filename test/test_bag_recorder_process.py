"""bag_recorder_node in its own process: SIGKILL then repair, SIGTERM finalises, full disk, bad folder.

The recorder is the console script started with ``--ros-args``; this process publishes. Conditions are
waited for with deadlines (the bag file's complete chunks, the process exit), never with sleeps.
"""

from __future__ import annotations

import io
import os
import resource
import shutil
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rclpy
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from rclpy.context import Context
from rclpy.node import Node
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

from crs_pbvs.bag.metadata import load_metadata
from crs_pbvs.bag.reader import open_bag
from crs_pbvs.bag.recording import software_version
from crs_pbvs.bag.repair import repair_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]
#: Deadlines: long enough for a recorder start (imports alone can take 25 s on a loaded two-core machine);
#: they only bound how long a failure takes to show, every wait ends when its condition holds.
START_S = 120.0
RECORDER = str(Path(sys.executable).with_name("bag_recorder_node"))
TOPIC = "/joint_states"


def complete_chunk_messages(path: Path) -> list[Message]:
    """Messages of every chunk whose record is complete on disk (an independent, minimal MCAP scan)."""
    data = path.read_bytes() if path.exists() else b""
    pos, out = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > len(data):
            break
        if opcode == 0x06:  # Chunk
            chunk = Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9 : pos + 9 + length])))
            out += [r for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]
        pos += 9 + length
    return out


def wait_for(condition: Callable[[], bool], timeout_s: float = START_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)  # polling a file / a process, not waiting for an effect to happen by itself
    return True


class Publisher:
    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context)
        self.node = Node("test_publisher", context=self.context)
        self.pub = self.node.create_publisher(JointState, TOPIC, 100)
        self.sent = 0

    def publish(self) -> None:
        self.pub.publish(JointState(name=["waist"], position=[float(self.sent)]))
        self.sent += 1

    def handshake(self, mcap_file: Path, proc: subprocess.Popen[str]) -> int:
        """Publish warm-up messages (positions -1, -2, ...) until one is on disk, then wait until the last
        one is: from then on both ends have matched (a volatile reader drops what a writer sends before the
        reader has matched it) and nothing older is in flight. Returns the messages on disk."""
        assert wait_for(lambda: self.pub.get_subscription_count() >= 1), stop(proc)
        n = 0
        deadline = time.monotonic() + START_S
        while not complete_chunk_messages(mcap_file):
            n += 1
            self.pub.publish(JointState(name=["waist"], position=[-float(n)]))
            assert time.monotonic() < deadline and proc.poll() is None, "no warm-up message reached the bag"
            time.sleep(0.01)  # pace the warm-up messages
        assert wait_for(lambda: -float(n) in on_disk_positions(mcap_file)), stop(proc)
        return len(complete_chunk_messages(mcap_file))

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def numbered(positions: list[float]) -> list[float]:
    """The positions after the warm-up messages (negative, which must all come first)."""
    k = 0
    while k < len(positions) and positions[k] < 0:
        k += 1
    assert k > 0
    return positions[k:]


def on_disk_positions(mcap_file: Path) -> list[float]:
    """The joint position of every message in a complete chunk (last float64 of the CDR: velocity and
    effort are empty, so position[0] is followed by their two 4-byte lengths)."""
    return [struct.unpack_from("<d", m.data, len(m.data) - 16)[0] for m in complete_chunk_messages(mcap_file)]


@pytest.fixture
def publisher() -> Iterator[Publisher]:
    p = Publisher()
    yield p
    p.close()


def start_recorder(out: Path, *extra: str, preexec: Callable[[], None] | None = None) -> subprocess.Popen[str]:
    args = [RECORDER, "--ros-args", "-p", f"output:={out}", "-p", f"topics:=[{TOPIC}]", *extra]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=preexec)


def stop(proc: subprocess.Popen[str]) -> str:
    if proc.poll() is None:
        proc.kill()
    out, _ = proc.communicate(timeout=60)
    return out


def test_sigkill_then_repair_recovers_every_complete_chunk(tmp_path: Path, publisher: Publisher) -> None:
    out = tmp_path / "killed"
    proc = start_recorder(
        out, "-p", "chunk_size:=1024", "-p", "flush_interval:=0.05", "-p", "fsync:=false", "-p", "custom_data:=[run=k]"
    )
    mcap_file = out / "killed_0.mcap"
    try:
        warm = publisher.handshake(mcap_file, proc)
        deadline = time.monotonic() + START_S
        while len(complete_chunk_messages(mcap_file)) < warm + 100:
            for _ in range(2):  # bursts well under the recorder's queue depth of 10 (bursts of 10 overflowed it
                publisher.publish()  # once under CI load: the first 6 messages were never taken)
            time.sleep(0.002)  # pace the publisher (about 1 kHz) so the recorder's queue never overflows
            assert time.monotonic() < deadline, f"the recorder wrote no 100 messages of {publisher.sent} sent"
        proc.send_signal(signal.SIGKILL)  # in the middle of recording: a partial chunk is in memory
        proc.wait(timeout=60)
    finally:
        stop(proc)
    on_disk = complete_chunk_messages(mcap_file)
    assert len(on_disk) >= warm + 100
    damaged = tmp_path / "damaged.mcap"
    shutil.copy(mcap_file, damaged)

    report = repair_bag(out)
    assert not report.files[0].was_complete
    assert report.message_count == len(on_disk) == report.files[0].recovered_messages
    with open_bag(out) as reader:
        positions = [m.message.position[0] for m in reader.read_messages()]
    assert positions == [struct.unpack_from("<d", m.data, len(m.data) - 16)[0] for m in on_disk]
    assert positions == on_disk_positions(damaged)
    sequence = numbered(positions)  # every message up to the last complete chunk, none missing
    # (the kill usually lands with a partial chunk in memory, but the recorder may have flushed everything
    # just before it: what was sent bounds what is recovered, it does not have to exceed it)
    assert sequence == [float(i) for i in range(len(sequence))] and len(sequence) <= publisher.sent
    with AnyReader([out]) as ar:
        assert sum(c.msgcount for c in ar.connections) == len(on_disk)
        assert [ar.deserialize(raw, c.msgtype).position[0] for c, _, raw in ar.messages()] == positions
    assert load_metadata(out).message_count == len(on_disk)
    # from the record written when recording began
    assert load_metadata(out).custom_data == {"software_version": software_version(), "run": "k"}


def test_sigterm_finalises_the_bag(tmp_path: Path, publisher: Publisher) -> None:
    out = tmp_path / "term"
    proc = start_recorder(out, "-p", "flush_interval:=0.05", "-p", "custom_data:=[version=0.1.0]")
    try:
        warm = publisher.handshake(out / "term_0.mcap", proc)
        for _ in range(50):
            publisher.publish()
        assert wait_for(lambda: 49.0 in on_disk_positions(out / "term_0.mcap")), stop(proc)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0
    finally:
        log = stop(proc)
    md = load_metadata(out)
    assert f"closed: {md.message_count} messages" in log
    assert md.message_count >= warm + 50
    assert md.custom_data == {"software_version": software_version(), "version": "0.1.0"}
    with AnyReader([out]) as ar:
        assert [c.msgcount for c in ar.connections] == [md.message_count]
    with open_bag(out) as reader:
        positions = [m.message.position[0] for m in reader.read_messages()]
        assert numbered(positions) == [float(i) for i in range(50)], positions
        (m,) = list(reader.messages())[:1]
        assert m.publish_time_ns != m.log_time_ns  # the sender's source timestamp (message info)


def _limit_file_size() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (24 * 1024, resource.RLIM_INFINITY))


def test_full_disk_stops_the_recorder_with_a_clear_error(tmp_path: Path, publisher: Publisher) -> None:
    out = tmp_path / "full"
    proc = start_recorder(
        out, "-p", "chunk_size:=2048", "-p", "fsync:=false", "-p", "flush_interval:=0.05", preexec=_limit_file_size
    )
    try:
        publisher.handshake(out / "full_0.mcap", proc)
        deadline = time.monotonic() + START_S
        while proc.poll() is None:
            publisher.publish()
            time.sleep(0.0005)  # pace the publisher until the 24 kB file limit stops the recorder
            assert time.monotonic() < deadline, f"the recorder still runs after {publisher.sent} messages"
        code = proc.wait(timeout=60)
    finally:
        log = stop(proc)
    assert code == 1, log
    assert "recording failed" in log and "full_0.mcap: write failed" in log and "File too large" in log
    report = repair_bag(out)
    with open_bag(out) as reader:
        positions = [m.message.position[0] for m in reader.read_messages()]
    assert 0 < report.message_count == len(positions)
    sequence = numbered(positions)
    assert sequence == [float(i) for i in range(len(sequence))]


def test_unwritable_output_is_an_error_at_start(tmp_path: Path) -> None:
    (tmp_path / "a_file").write_text("in the way")
    proc = start_recorder(tmp_path / "a_file" / "bag")
    code = proc.wait(timeout=START_S)
    log = stop(proc)
    assert code == 2
    assert "cannot start" in log and str(tmp_path / "a_file" / "bag") in log and "Traceback" not in log
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        proc = start_recorder(locked / "bag")
        assert proc.wait(timeout=START_S) == 2
        assert "cannot start" in stop(proc)
