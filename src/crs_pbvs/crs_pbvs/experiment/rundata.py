"""Time series of a run read back from its bag, for the figures and the summaries.

Times are the header stamps (the image time; simulated time for in-process runs) in seconds, relative to
the first stamp of the bag. The scenario stored in the bag's ``custom_data`` (key ``scenario``) gives the
desired pose; a bag without one still plots, without the desired lines.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

import crs_common.ros.conversions as conv
from crs_common.ros import interfaces as itf
from crs_robot_sim.kinematics import JOINT_NAMES

from ..bag.errors import BagError
from ..bag.reader import open_bag
from .plots import RunData
from .scenario import Scenario, ScenarioError, scenario_from_dict

#: The topics a run's figures read.
RUN_DATA_TOPICS = (
    itf.PBVS_ERROR.name,
    itf.TRUE_OBJECT_POSE.name,
    itf.OBJECT_POSE.name,
    itf.FEATURES.name,
    itf.CAMERA_INFO.name,
    itf.JOINT_STATES.name,
)


def scenario_of_bag(custom_data: dict[str, str] | None) -> Scenario | None:
    """The scenario a run recorded in its metadata, or None when the bag has none."""
    import yaml

    text = (custom_data or {}).get("scenario")
    if not text:
        return None
    try:
        data = yaml.safe_load(text)
        return scenario_from_dict(data) if isinstance(data, dict) else None
    except (yaml.YAMLError, ScenarioError):
        return None


def load_run_data(path: str | os.PathLike[str]) -> RunData:
    """Read the graph's topics of a bag into a :class:`RunData`; raises :class:`BagError` for a bad bag."""
    series: dict[str, list[tuple[int, Any]]] = {t: [] for t in RUN_DATA_TOPICS}
    convert: dict[str, Callable[[Any], Any]] = {
        itf.PBVS_ERROR.name: conv.twist_to_error,
        itf.TRUE_OBJECT_POSE.name: conv.pose_stamped_to_T,
        itf.OBJECT_POSE.name: conv.pose_stamped_to_T,
        itf.FEATURES.name: conv.polygon_to_features,
        itf.CAMERA_INFO.name: lambda m: (int(m.width), int(m.height)),
        itf.JOINT_STATES.name: lambda m: (
            conv.joint_positions(m, JOINT_NAMES),
            np.array([m.velocity[list(m.name).index(n)] for n in JOINT_NAMES]) if len(m.velocity) else np.zeros(5),
        ),
    }
    with open_bag(path) as reader:
        present = [t for t in RUN_DATA_TOPICS if t in reader.topics]
        if not present:
            raise BagError(f"{path}: none of the simulator's topics {list(RUN_DATA_TOPICS)} is in the bag")
        custom = reader.custom_data
        for item in reader.read_messages(present):
            try:
                value = convert[item.topic](item.message)
            except conv.ConversionError:
                continue  # a malformed message is skipped, as the nodes skip it
            series[item.topic].append((conv.stamp_to_ns(item.message.header.stamp), value))

    stamps = [s for values in series.values() for s, _ in values]
    t0 = min(stamps) if stamps else 0

    def times(topic: str) -> np.ndarray:
        return np.array([(s - t0) * 1e-9 for s, _ in series[topic]])

    def stack(topic: str, shape: tuple[int, ...]) -> np.ndarray:
        values = [v for _, v in series[topic]]
        return np.array(values).reshape(-1, *shape) if values else np.zeros((0, *shape))

    scenario = scenario_of_bag(custom)
    joints = series[itf.JOINT_STATES.name]
    size = series[itf.CAMERA_INFO.name][-1][1] if series[itf.CAMERA_INFO.name] else (1280, 1024)
    features = [v for _, v in series[itf.FEATURES.name]]
    n_points = max((len(f) for f in features), default=8)
    return RunData(
        t_error=times(itf.PBVS_ERROR.name),
        error=stack(itf.PBVS_ERROR.name, (6,)),
        t_true=times(itf.TRUE_OBJECT_POSE.name),
        T_true=stack(itf.TRUE_OBJECT_POSE.name, (4, 4)),
        t_estimate=times(itf.OBJECT_POSE.name),
        T_estimate=stack(itf.OBJECT_POSE.name, (4, 4)),
        estimator_label=scenario.estimator if scenario is not None else "estimate",
        t_features=times(itf.FEATURES.name),
        features=np.array([f for f in features if len(f) == n_points]).reshape(-1, n_points, 2),
        image_size=size,
        t_joints=times(itf.JOINT_STATES.name),
        q=np.array([q for _, (q, _) in joints]).reshape(-1, 5),
        qdot=np.array([qd for _, (_, qd) in joints]).reshape(-1, 5),
        T_desired=None if scenario is None else scenario.T_cameradesired_object,
        title=f"PBVS run ({scenario.estimator})" if scenario is not None else f"PBVS run {os.fspath(path)}",
    )
