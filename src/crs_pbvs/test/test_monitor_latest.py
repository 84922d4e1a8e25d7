"""The monitor's newest message per topic: deserialised on access, and a message deserialised earlier is never served
for newer bytes (the cache is keyed by the bytes object it was made from)."""

from __future__ import annotations

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from crs_pbvs.experiment.monitor import LatestMessages


def test_newest_bytes_win_over_a_cached_message() -> None:
    latest = LatestMessages({"/a": String, "/b": String})
    first = serialize_message(String(data="first"))
    latest.put("/a", first, String(data="given with the bytes"))
    assert latest["/a"].data == "given with the bytes"  # the message handed over with its bytes, not re-read
    latest.put("/a", serialize_message(String(data="second")))  # no message: the next access reads these bytes
    assert latest["/a"].data == "second"
    assert latest["/a"] is latest["/a"]  # deserialised once
    latest._raw["/b"] = serialize_message(String(data="written by the monitor"))  # the monitor's own write
    assert latest["/b"].data == "written by the monitor"
    latest.put("/a", first)  # the same bytes object again, after others: read anew, not the first cached message
    assert latest["/a"].data == "first"
    assert sorted(latest) == ["/a", "/b"] and len(latest) == 2
