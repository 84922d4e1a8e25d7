"""Bags of the in-process graph: every message the graph published is in the bag, byte for byte, read
by rosbags (folder and bare .mcap) and mcap_ros2's decoder; log times are simulated time; re-running
the recorded estimator over the bag reproduces the recorded estimates exactly.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from crs_common.ros.interfaces import GRAPH_TOPICS
from crs_pbvs.bag.info import bag_info
from crs_pbvs.bag.metadata import load_metadata
from crs_pbvs.bag.reader import open_bag
from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.reestimate import reestimate_bag
from crs_pbvs.experiment.scenario import load_scenario, scenario_from_dict

pytestmark = pytest.mark.ros
DURATION_S = 1.5


def run_graph(bag: Path, estimator: str) -> tuple[dict[str, list[bytes]], dict[str, int]]:
    with InProcessGraph(
        load_scenario(None), estimator=estimator, pixel_noise=0.5, bag_dir=bag, keep_messages=True
    ) as g:
        result = g.run(duration=DURATION_S)
        published = {t: list(v) for t, v in g.monitor.messages.items()}
    return published, result.message_counts


@pytest.fixture(scope="module")
def ekf_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, list[bytes]], dict[str, int]]:
    bag = tmp_path_factory.mktemp("graph") / "ekf_run"
    published, counts = run_graph(bag, "ekf")
    return bag, published, counts


def test_graph_bag_holds_every_published_message(ekf_bag) -> None:  # type: ignore[no-untyped-def]
    bag, published, counts = ekf_bag
    md = load_metadata(bag)
    in_bag = {t.name: t.message_count for t in md.topics}
    # the recorder adds /tf from the joint states, at most one every 1/camera_rate (test_live_view checks them)
    assert {t: n for t, n in in_bag.items() if t != "/tf"} == counts
    assert counts["/joint_states"] / 5 <= in_bag["/tf"] <= counts["/joint_states"]
    assert counts == {t: len(v) for t, v in published.items()}
    assert set(counts) == set(GRAPH_TOPICS) and counts["/object_pose_with_covariance"] > 0
    with open_bag(bag) as reader:
        recorded = {t: [m.data for m in reader.messages([t])] for t in GRAPH_TOPICS}
        log_times = [m.log_time_ns for m in reader.messages()]
    assert recorded == published  # byte for byte, per topic, in order
    assert 0 <= min(log_times) and max(log_times) <= round(DURATION_S * 1e9)  # simulated time
    scenario = scenario_from_dict(yaml.safe_load(md.custom_data["scenario"]))  # type: ignore[index]
    assert (scenario.estimator, scenario.pixel_noise) == ("ekf", 0.5)  # the scenario that was run

    with AnyReader([bag]) as ar:
        assert {c.topic: c.msgcount for c in ar.connections} == in_bag
        n = sum(1 for c, _, raw in ar.messages() if ar.deserialize(raw, c.msgtype) is not None)
    assert n == md.message_count
    with AnyReader([bag / "ekf_run_0.mcap"]) as ar:
        assert sum(1 for c, _, raw in ar.messages() if ar.deserialize(raw, c.msgtype) is not None) == n
    with open(bag / "ekf_run_0.mcap", "rb") as stream:
        decoded = list(make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(decoded) == n
    assert bag_info(bag).message_count == n


def test_reestimating_with_the_recorded_estimator_reproduces_it(ekf_bag, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    bag, _, _ = ekf_bag
    summary = reestimate_bag(bag, tmp_path / "re", ["ekf", "posit", "epnp"])
    assert summary.frames > 0 and summary.estimators["ekf"].estimates == summary.frames
    with open_bag(tmp_path / "re") as out:
        for recorded, redone in (
            ("/object_pose", "/reestimate/ekf/object_pose"),
            ("/object_pose_with_covariance", "/reestimate/ekf/object_pose_with_covariance"),
        ):
            a = [m.message for m in out.read_messages([recorded])]
            b = [m.message for m in out.read_messages([redone])]
            assert len(a) == len(b) == summary.frames and a == b  # exactly, every float
        posit = [m.message for m in out.read_messages(["/reestimate/posit/object_pose"])]
        assert len(posit) == summary.frames
        # one status per frame (the re-run's nodes publish /diagnostics on every frame, a live node once a second)
        assert len(list(out.read_messages(["/reestimate/ekf/diagnostics"]))) == summary.frames
        assert len(list(out.read_messages(["/diagnostics"]))) < summary.frames
    md = load_metadata(tmp_path / "re")  # the new bag, read by both independent readers
    with AnyReader([tmp_path / "re"]) as ar:
        assert {c.topic: c.msgcount for c in ar.connections} == {t.name: t.message_count for t in md.topics}
        poses = [
            ar.deserialize(raw, c.msgtype) for c, _, raw in ar.messages() if c.topic == "/reestimate/ekf/object_pose"
        ]
    with open_bag(tmp_path / "re") as out:
        ours = [m.message for m in out.read_messages(["/reestimate/ekf/object_pose"])]
    assert [p.pose.position.z for p in poses] == [m.pose.position.z for m in ours] and len(poses) == summary.frames
    with open(tmp_path / "re" / "re_0.mcap", "rb") as stream:
        n = sum(1 for _ in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert n == md.message_count
    for s in summary.estimators.values():  # compared with the truth of the same images
        assert s.rms_translation_m < 0.01 and s.rms_rotation_rad < 0.05


def test_posit_run_reestimated_into_the_original_topics(tmp_path: Path) -> None:
    published, _ = run_graph(tmp_path / "posit_run", "posit")
    reestimate_bag(tmp_path / "posit_run", tmp_path / "replaced", ["posit"], namespace="")
    with open_bag(tmp_path / "replaced") as out:
        assert [m.data for m in out.messages(["/object_pose"])] == published["/object_pose"]
        assert [m.data for m in out.messages(["/camera/features"])] == published["/camera/features"]


def _mcap_messages(bag: Path) -> dict[str, list[tuple[int, int, int, bytes]]]:
    """Per topic: (sequence, log time, publish time, data) of every message, read by the mcap library itself."""
    out: dict[str, list[tuple[int, int, int, bytes]]] = {}
    with (bag / f"{bag.name}_0.mcap").open("rb") as f:
        for _, channel, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((m.sequence, m.log_time, m.publish_time, m.data))
    return out


def test_held_taps_make_the_bag_of_immediate_writes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The graph's recorder holds each tick's messages and writes them in one batch when the tick is settled: the
    bag has the messages, log and publish times and sequences that a recorder writing each at once gives."""
    from crs_pbvs.bag import recorder_node

    made: list[bool] = []

    class Recorder(recorder_node.BagRecorderNode):
        def __init__(self, **kwargs: object) -> None:
            made.append(bool(kwargs.get("hold_taps")))
            super().__init__(**{**kwargs, "hold_taps": hold})  # type: ignore[arg-type]

    monkeypatch.setattr(recorder_node, "BagRecorderNode", Recorder)
    bags = {}
    for hold in (True, False):
        bags[hold] = tmp_path / f"hold_{hold}"
        with InProcessGraph(load_scenario(None), estimator="ekf", pixel_noise=0.5, bag_dir=bags[hold]) as g:
            g.run(duration=1.0)
            if hold:
                assert g.recorder._held == []  # written when the last tick settled, before run() returned
    assert made == [True, True]  # the graph asks for held taps
    held, immediate = _mcap_messages(bags[True]), _mcap_messages(bags[False])
    assert set(held) == {*GRAPH_TOPICS, "/tf"} and len(held["/tf"]) > 10
    assert held == immediate
    md_held, md_immediate = load_metadata(bags[True]), load_metadata(bags[False])
    assert md_held.topics == md_immediate.topics  # the same counts and offered QoS per topic
    assert (md_held.starting_time_ns, md_held.duration_ns, md_held.message_count) == (
        md_immediate.starting_time_ns, md_immediate.duration_ns, md_immediate.message_count)
