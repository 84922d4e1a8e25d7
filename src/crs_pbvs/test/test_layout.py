"""The Foxglove layout in the repository names panels that exist and topics and fields the graph has."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from crs_pbvs.bag.reader import message_class
from crs_pbvs.bag.recording import GRAPH_TOPIC_TYPES

LAYOUT = Path(__file__).resolve().parents[3] / "foxglove" / "crs_pbvs_layout.json"
_STEP = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def _resolve(path: str) -> str:
    """The ROS type of the field a Foxglove message path such as ``/pbvs/error.twist.linear.x`` names."""
    topic, _, fields = path.partition(".")
    cls = message_class(GRAPH_TOPIC_TYPES[topic])
    assert cls is not None, topic
    field_type = GRAPH_TOPIC_TYPES[topic]
    for step in fields.split("."):
        match = _STEP.match(step)
        assert match, f"{path}: bad step {step!r}"
        types = cls().get_fields_and_field_types()
        assert match.group(1) in types, f"{path}: {cls.__name__} has no field {match.group(1)!r}"
        field_type = types[match.group(1)]
        if match.group(2) is not None:
            assert field_type.startswith("sequence<"), f"{path}: {step} indexes a non-sequence {field_type}"
            field_type = field_type[len("sequence<"):-1]
        if "/" in field_type:
            pkg, name = field_type.split("/")
            cls = message_class(f"{pkg}/msg/{name}")
    return field_type


def test_layout_panels_topics_and_plot_paths_exist() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = _leaves(layout["layout"])
    assert set(panels) == set(layout["configById"])
    kinds = sorted(p.split("!")[0] for p in panels)
    assert kinds == ["3D", "Image", "Plot", "Plot"]
    three_d = next(v for k, v in layout["configById"].items() if k.startswith("3D!"))
    assert three_d["followTf"] == "base_link" and three_d["topics"]["/scene/markers"]["visible"]
    image = next(v for k, v in layout["configById"].items() if k.startswith("Image!"))
    assert image["imageMode"]["imageTopic"] == "/camera/image/compressed"
    plots = [v for k, v in layout["configById"].items() if k.startswith("Plot!")]
    paths = [p["value"] for plot in plots for p in plot["paths"]]
    assert len(paths) == 6 + 5  # the six error components and the five joints
    assert all(_resolve(p) == "double" for p in paths)
    assert {p.split(".")[0] for p in paths} == {"/pbvs/error", "/joint_states"}
