"""The faults in the in-process graph: late features keep their image stamp and reach the estimator latency
later, posit_ransac reports its inliers in /diagnostics, the controller is told the configured hand-eye
transform, and a run with faults is still deterministic for a seed."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.serialization import deserialize_message

from crs_common.ros import conversions as rc
from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.scenario import load_scenario

pytestmark = pytest.mark.ros

FAULTS = {"latency": 0.1, "outlier_probability": 0.1, "drop_probability": 0.2,
          "hand_eye_error": [0.002, 0.0, 0.0, 0.0, 0.0, 0.01]}  # fmt: skip


def _run(seconds: float) -> tuple[InProcessGraph, dict[str, list[bytes]]]:
    s = load_scenario().replace(estimator="posit_ransac", pixel_noise=0.5, seed=4, faults=FAULTS)
    graph = InProcessGraph(s, keep_messages=True)
    try:
        graph.run(duration=seconds)
        return graph, {topic: list(msgs) for topic, msgs in graph.monitor.messages.items()}
    finally:
        graph.close()


def test_faults_in_the_graph() -> None:
    graph, messages = _run(1.5)
    p = graph.scenario
    assert list(graph.nodes["pbvs_controller"].get_parameter("hand_eye").value) == list(p.configured_hand_eye)
    assert list(graph.nodes["robot_sim"].get_parameter("hand_eye").value) == list(p.hand_eye)
    features = [deserialize_message(b, PolygonStamped) for b in messages["/camera/features"]]
    truth = [deserialize_message(b, PoseStamped) for b in messages["/ground_truth/object_pose"]]
    truth_stamps = [rc.stamp_to_ns(m.header.stamp) for m in truth]
    stamps = [rc.stamp_to_ns(f.header.stamp) for f in features]
    assert set(stamps) <= set(truth_stamps) and stamps == sorted(stamps)  # image stamps, in order
    assert 0.55 < len(stamps) / len([t for t in truth_stamps if t <= truth_stamps[-1] - 100_000_000]) < 0.95
    ages, masks = [], []
    for b in messages["/diagnostics"]:
        for status in deserialize_message(b, DiagnosticArray).status:
            if status.name == "pose_estimator" and status.level != rc.ERROR:
                values = rc.diagnostic_values(status)
                ages.append(float(values["latency_s"]))
                masks.append(values["inlier_mask"])
    assert ages and min(ages) >= 0.1 - 1e-9  # estimated at least latency after the image
    assert any("0" in m for m in masks) and all(len(m) == 8 for m in masks)  # outliers left out, said so
    # deterministic with faults: the same seed gives the same features
    _, again = _run(1.5)
    uv_a = [rc.polygon_to_features(f) for f in features]
    uv_b = [rc.polygon_to_features(deserialize_message(b, PolygonStamped)) for b in again["/camera/features"]]
    assert len(uv_a) == len(uv_b) and all(np.array_equal(a, b, equal_nan=True) for a, b in zip(uv_a, uv_b, strict=True))
