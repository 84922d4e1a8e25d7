"""Pictures of a run's scene from its bag (matplotlib): the 3D scene beside the rendered camera view.

The 3D side draws the primitives of the bag's ``/scene/markers`` (the very marker data a viewer gets); a
bag recorded before the scene existed has none, and then the same :func:`geometry.scene_primitives` is
evaluated on its recorded joint states and estimates (the figure's title says which). The camera side is
:func:`crs_vision_sim.render.render_view` on the recorded features (their traces so far, the true cube
of the same image, the desired features of the scenario). ``scene_figure`` writes one PNG at one
instant; ``scene_animation`` a GIF over the run (Pillow, through matplotlib's writer).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter

import crs_common.ros.conversions as conv
from crs_common.ros import interfaces as itf
from crs_common.se3 import inverse
from crs_common.validation import FloatArray
from crs_robot_sim.kinematics import JOINT_NAMES, forward_kinematics
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.render import render_view
from crs_vision_sim.sensor import image_features

from ..bag.errors import BagError
from ..bag.reader import open_bag
from ..experiment.plots import RunData, save_figure
from ..experiment.rundata import load_run_data, scenario_of_bag
from .geometry import Primitive, SceneState, scene_primitives
from .markers import primitives_from_markers


@dataclass
class SceneFrames:
    """The scene at the instants ``t`` (s from the run's start), each a dict name -> Primitive."""

    t: FloatArray
    frames: list[dict[str, Primitive]]
    source: str  # "/scene/markers" or "/joint_states"
    run: RunData
    desired_features: FloatArray | None


def load_scene_frames(path: str | os.PathLike[str], max_frames: int | None = None) -> SceneFrames:
    """The scene of a bag (see the module docstring), at most ``max_frames`` instants evenly spread."""
    run = load_run_data(path)
    with open_bag(path) as reader:
        scenario = scenario_of_bag(reader.custom_data)
        stamps: list[int] = []
        frames: list[dict[str, Primitive]] = []
        first_joint_ns = 0
        if itf.JOINT_STATES.name in reader.topics:
            first = next(iter(reader.read_messages([itf.JOINT_STATES.name])), None)
            first_joint_ns = 0 if first is None else conv.stamp_to_ns(first.message.header.stamp)
        if itf.SCENE_MARKERS.name in reader.topics:
            source = itf.SCENE_MARKERS.name
            for item in reader.read_messages([itf.SCENE_MARKERS.name]):
                if item.message.markers:
                    stamps.append(conv.stamp_to_ns(item.message.markers[0].header.stamp))
                    frames.append(primitives_from_markers(item.message))
        else:
            source = itf.JOINT_STATES.name
            if scenario is None:
                raise BagError(f"{path}: no /scene/markers and no scenario in custom_data to draw the scene from")
            T_base_cd = scenario.T_base_object @ inverse(scenario.T_cameradesired_object)
            poses = {conv.stamp_to_ns(i.message.header.stamp): i.message
                     for i in reader.read_messages([itf.CAMERA_POSE.name])}
            path_points: list[FloatArray] = []
            estimate: FloatArray | None = None
            estimate_topic = itf.OBJECT_POSE.name
            estimates = {conv.stamp_to_ns(i.message.header.stamp): conv.pose_stamped_to_T(i.message)
                         for i in reader.read_messages([estimate_topic])} if estimate_topic in reader.topics else {}
            for item in reader.read_messages([itf.JOINT_STATES.name]):
                stamp = conv.stamp_to_ns(item.message.header.stamp)
                q = conv.joint_positions(item.message, JOINT_NAMES)
                T_base_camera = forward_kinematics(q) @ scenario.T_tool0_camera
                path_points.append(T_base_camera[:3, 3])
                if stamp in estimates and stamp in poses:
                    estimate = conv.pose_stamped_to_T(poses[stamp]) @ estimates[stamp]
                state = SceneState(q=q, T_tool0_camera=scenario.T_tool0_camera, T_base_object=scenario.T_base_object,
                                   T_base_cameradesired=T_base_cd, T_base_object_estimate=estimate,
                                   camera_path=np.array(path_points))
                stamps.append(stamp)
                frames.append({p.name: p for p in scene_primitives(state)})
    if not frames:
        raise BagError(f"{path}: no scene to draw (no /scene/markers or /joint_states messages)")
    # on RunData's clock: its times count from the bag's first stamp, and its first joint state is at t_joints[0]
    t = (np.array(stamps) - first_joint_ns) * 1e-9 + (run.t_joints[0] if len(run.t_joints) else 0.0)
    if max_frames is not None and len(frames) > max_frames:
        keep = np.unique(np.linspace(0, len(frames) - 1, max_frames).round().astype(int))
        t, frames = t[keep], [frames[k] for k in keep]
    desired = None
    if scenario is not None:
        desired = image_features(PinholeCamera(), scenario.T_cameradesired_object)
    return SceneFrames(t, frames, source, run, desired)


def _draw_scene(ax: Any, frame: dict[str, Primitive]) -> None:
    ax.cla()
    for p in frame.values():
        colour = p.colour[:3]
        alpha = p.colour[3]
        if p.kind == "line_list":
            for a, b in p.points.reshape(-1, 2, 3):
                ax.plot(*zip(a, b, strict=True), color=colour, alpha=alpha, lw=1.2)
        elif p.kind == "line_strip":
            ax.plot(*p.points.T, color=colour, alpha=alpha, lw=4 if p.name == "arm" else 1.0, label=p.name)
        else:
            ax.scatter(*p.points.T, color=colour, alpha=alpha, s=25)
    ax.set_xlim(-0.5, 0.3)
    ax.set_ylim(-0.4, 0.4)
    ax.set_zlim(0.0, 0.8)
    ax.set_box_aspect((0.8, 0.8, 0.8))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=25, azim=150)


def _camera_image(scene: SceneFrames, t: float) -> np.ndarray:
    run = scene.run
    cam = PinholeCamera()
    k = int(np.searchsorted(run.t_features, t, side="right")) - 1
    if k < 0:
        return render_view(cam, None, desired=scene.desired_features)
    j = int(np.argmin(np.abs(run.t_true - run.t_features[k]))) if len(run.t_true) else -1
    T_true = run.T_true[j] if j >= 0 else None
    traces = list(run.features[: k + 1])
    image = render_view(cam, T_true, run.features[k], scene.desired_features, traces)
    return np.ascontiguousarray(image[:, :, ::-1])  # BGR -> RGB for matplotlib


def _figure() -> tuple[Any, Any, Any]:
    fig = plt.figure(figsize=(12, 5.2))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    return fig, ax3, ax2


def _draw(scene: SceneFrames, k: int, fig: Any, ax3: Any, ax2: Any) -> None:
    t = float(scene.t[k])
    _draw_scene(ax3, scene.frames[k])
    ax3.set_title(f"scene at t = {t:5.2f} s (from {scene.source}): arm, camera frustum (ghost: desired),\n"
                  "cube true (grey) and estimated (red), camera path", fontsize=9)
    ax2.cla()
    ax2.imshow(_camera_image(scene, t))
    ax2.set_title("rendered camera view: cube edges, features (red), desired (green rings), traces", fontsize=9)
    ax2.set_axis_off()


def scene_figure(path: str | os.PathLike[str], out: str | os.PathLike[str], t: float | None = None) -> Path:
    """PNG of the scene and camera view at ``t`` s (default: 15 % into the run, mid-motion)."""
    scene = load_scene_frames(path)
    target = float(scene.t[-1]) * 0.15 if t is None else t
    k = int(np.argmin(np.abs(scene.t - target)))
    fig, ax3, ax2 = _figure()
    _draw(scene, k, fig, ax3, ax2)
    return save_figure(fig, out, dpi=90)


def scene_animation(path: str | os.PathLike[str], out: str | os.PathLike[str], frames: int = 60,
                    fps: int = 10) -> Path:
    """GIF of the run: ``frames`` instants evenly spread, ``fps`` frames per second."""
    if frames < 2 or not fps > 0:
        raise BagError(f"animation: expected >= 2 frames and fps > 0, got {frames} and {fps}")
    scene = load_scene_frames(path, max_frames=frames)
    fig, ax3, ax2 = _figure()
    animation = FuncAnimation(fig, lambda k: _draw(scene, k, fig, ax3, ax2), frames=len(scene.frames))
    out_path = Path(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    animation.save(out_path, writer=PillowWriter(fps=fps), dpi=60)
    plt.close(fig)
    return out_path
