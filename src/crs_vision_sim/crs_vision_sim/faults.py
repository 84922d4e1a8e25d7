"""Faults of a real camera (pure module, no rclpy): outliers, dropped frames, latency, occlusion, calibration.

:class:`Faults` holds the scenario's ``faults:`` block (the names below are a public contract), all off by
default. What each one means, exactly:

- ``outlier_probability`` (per visible point and frame) and ``outlier_px``: the point is displaced by
  exactly ``outlier_px`` px in a uniformly random direction (a mismatched feature), after the pixel noise;
- ``drop_probability`` (per frame): the frame is not delivered (no features, no camera_info);
- ``latency`` (s): the frame's features are published ``latency`` s after the image time, the header stamp
  staying the image time (:class:`DelayLine`; frames leave in the order they were taken);
- ``occlusion_probability`` (per point and frame): the point is hidden (NaN row), before outliers are drawn;
- ``focal_error`` (relative) and ``principal_point_error`` (px): the camera the *estimator* is told about
  (``/camera/camera_info``) has the focal length ``f (1 + focal_error)`` and the principal point
  ``(u0 + e, v0 + e)``; the images are still those of the true camera (:func:`estimator_camera`);
- ``hand_eye_error`` [x y z (m), phi alpha psi (rad, ZYX)]: the ``T_tool0_camera`` the *controller* is told
  about is the pose vector ``hand_eye + hand_eye_error`` (componentwise, "configured minus true"); the arm
  carries the true one (:func:`configured_hand_eye`).

Randomness: :class:`FaultInjector` draws from its own generator, seeded by ``(seed, FAULT_STREAM)``, so the
pixel-noise stream of a seed is the same with and without faults. Every frame draws the same numbers
whatever the probabilities (one drop draw, then per point an occlusion draw, an outlier draw and a
direction), so that at one seed the faulty points of a lower level are a subset of those of a higher one.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from crs_common.validation import FloatArray

from .camera import CameraError, PinholeCamera

#: The names of the scenario's ``faults:`` block, in order (outside scripts rely on them).
FAULT_NAMES: tuple[str, ...] = (
    "outlier_probability",
    "outlier_px",
    "drop_probability",
    "latency",
    "occlusion_probability",
    "focal_error",
    "principal_point_error",
    "hand_eye_error",
)
#: Second entropy word of the fault generator's seed (the pixel noise uses the seed alone).
FAULT_STREAM = 0xFA17
#: Ranges (inclusive) of the scalar faults, also the vision_sim parameter ranges.
FAULT_RANGES: dict[str, tuple[float, float]] = {
    "outlier_probability": (0.0, 1.0),
    "outlier_px": (0.0, 10000.0),
    "drop_probability": (0.0, 1.0),
    "latency": (0.0, 10.0),
    "occlusion_probability": (0.0, 1.0),
    "focal_error": (-0.5, 0.5),
    "principal_point_error": (-1000.0, 1000.0),
}
#: Unit and meaning of each fault, for parameter descriptors and documentation.
FAULT_DESCRIPTIONS: dict[str, str] = {
    "outlier_probability": "probability per visible point and frame of a gross outlier, 1",
    "outlier_px": "size of an outlier's displacement (random direction), px",
    "drop_probability": "probability per frame that the frame is not delivered, 1",
    "latency": "time between the image and the publication of its features (stamp = image time), s",
    "occlusion_probability": "probability per point and frame that the point is hidden, 1",
    "focal_error": "relative error of the focal length in the published camera_info (0.02 = 2 %), 1",
    "principal_point_error": "error added to u0 and v0 in the published camera_info, px",
    "hand_eye_error": "configured minus true T_tool0_camera: x y z (m), phi alpha psi (rad, ZYX)",
}


class FaultError(CameraError):
    """An invalid fault setting (unknown name, out of range, wrong type)."""


@dataclass(frozen=True)
class Faults:
    """The fault model of a run (see the module docstring); every field off by default."""

    outlier_probability: float = 0.0
    outlier_px: float = 50.0
    drop_probability: float = 0.0
    latency: float = 0.0
    occlusion_probability: float = 0.0
    focal_error: float = 0.0
    principal_point_error: float = 0.0
    hand_eye_error: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name, (lo, hi) in FAULT_RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise FaultError(f"faults.{name}: expected a finite number, got {value!r}")
            if not lo <= value <= hi:
                raise FaultError(f"faults.{name}: expected a value in [{lo:g}, {hi:g}], got {value!r}")
            object.__setattr__(self, name, float(value))
        he = self.hand_eye_error
        if not isinstance(he, list | tuple | np.ndarray) or len(he) != 6:
            raise FaultError(f"faults.hand_eye_error: expected a list of 6 numbers [x y z phi alpha psi], got {he!r}")
        values = []
        for i, v in enumerate(he):
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating) or not math.isfinite(v):
                raise FaultError(f"faults.hand_eye_error[{i}]: expected a finite number, got {v!r}")
            values.append(float(v))
        object.__setattr__(self, "hand_eye_error", tuple(values))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> Faults:
        """Faults from a mapping (missing names off); an unknown name is a :class:`FaultError` naming it."""
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise FaultError(f"faults: expected a mapping of {', '.join(FAULT_NAMES)}, got {data!r}")
        unknown = sorted(set(data) - set(FAULT_NAMES))
        if unknown:
            raise FaultError(f"faults: unknown field(s) {', '.join(unknown)}; valid fields: {', '.join(FAULT_NAMES)}")
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Plain YAML-ready values, in :data:`FAULT_NAMES` order."""
        return {
            f.name: [float(v) for v in getattr(self, f.name)] if f.name == "hand_eye_error" else getattr(self, f.name)
            for f in dataclasses.fields(self)
        }

    def replace(self, **changes: Any) -> Faults:
        return Faults.from_dict({**self.to_dict(), **changes})

    @property
    def image_faults(self) -> bool:
        """True when some per-frame fault (outliers, drops, occlusion) is on."""
        return (self.outlier_probability > 0 and self.outlier_px > 0) or self.drop_probability > 0 or (
            self.occlusion_probability > 0
        )


NO_FAULTS = Faults()


@dataclass(frozen=True)
class FaultedFrame:
    """One frame after the faults: what is delivered, and what was done to it."""

    image_points: FloatArray  # (N, 2) px, NaN rows for points not visible or occluded
    dropped: bool  # the frame is not delivered at all
    occluded: NDArray[np.bool_]  # (N,) points hidden by the occlusion fault (they were visible)
    outliers: NDArray[np.bool_]  # (N,) points displaced by outlier_px


class FaultInjector:
    """Applies the per-frame faults of :class:`Faults` to image points; one instance per camera stream.

    ``faults`` may be replaced at any time (a parameter change); the generator goes on.
    """

    def __init__(self, faults: Faults = NO_FAULTS, seed: int = 0) -> None:
        if not isinstance(faults, Faults):
            raise FaultError(f"faults: expected a Faults, got {type(faults).__name__}")
        self.faults = faults
        self.rng = np.random.default_rng([int(seed), FAULT_STREAM])
        self.frames = 0
        self.dropped = 0
        self.outliers = 0
        self.occluded = 0

    def apply(self, image_points: FloatArray) -> FaultedFrame:
        """The faulty version of one frame's image points (N,2) px (NaN rows: not visible)."""
        uv = np.array(image_points, dtype=np.float64)
        n = len(uv)
        f = self.faults
        if f.drop_probability == 0.0 and f.occlusion_probability == 0.0 and f.outlier_probability == 0.0:
            # no per-frame fault can happen (a draw in [0, 1) is never below 0): the generator skips the frame's
            # 1 + 3N doubles (one 64-bit step of PCG64 each), so the stream goes on as if they had been drawn
            bits = self.rng.bit_generator
            if isinstance(bits, np.random.PCG64):
                bits.advance(1 + 3 * n)
            else:  # a generator given from outside: draw them
                self.rng.random(1 + 3 * n)
            self.frames += 1
            none = np.zeros(n, dtype=bool)
            return FaultedFrame(uv, False, none, none.copy())
        draws = self.rng.random(1 + 3 * n)  # the same draws whatever the probabilities (nested fault sets)
        dropped = bool(draws[0] < f.drop_probability)
        visible = ~np.isnan(uv[:, 0])
        occluded = visible & (draws[1 : 1 + n] < f.occlusion_probability)
        uv[occluded] = np.nan
        outliers = visible & ~occluded & (draws[1 + n : 1 + 2 * n] < f.outlier_probability) & (f.outlier_px > 0)
        if outliers.any():
            angle = 2.0 * math.pi * draws[1 + 2 * n :][outliers]
            uv[outliers] += f.outlier_px * np.column_stack([np.cos(angle), np.sin(angle)])
        self.frames += 1
        self.dropped += int(dropped)
        self.outliers += int(outliers.sum())
        self.occluded += int(occluded.sum())
        return FaultedFrame(uv, dropped, occluded, outliers)


def estimator_camera(camera: PinholeCamera, faults: Faults) -> PinholeCamera:
    """The camera the estimator is told about: focal length ``f (1 + focal_error)``, principal point + e px."""
    if faults.focal_error == 0.0 and faults.principal_point_error == 0.0:
        return camera
    e = faults.principal_point_error
    u0, v0 = camera.principal_point
    return dataclasses.replace(
        camera,
        focal_length=camera.focal_length * (1.0 + faults.focal_error),
        principal_point=(u0 + e, v0 + e),
    )


def configured_hand_eye(hand_eye: Any, faults: Faults) -> tuple[float, ...]:
    """The hand-eye pose vector the controller is told about: ``hand_eye + hand_eye_error`` (6,)."""
    he = np.asarray(hand_eye, dtype=np.float64)
    if he.shape != (6,) or not np.isfinite(he).all():
        raise FaultError(f"hand_eye: expected 6 finite numbers [x y z phi alpha psi], got {np.asarray(hand_eye)!r}")
    return tuple(float(v) for v in he + np.asarray(faults.hand_eye_error))


T = TypeVar("T")


class DelayLine(Generic[T]):
    """The latency fault: items pushed at their image time leave, in push order, ``latency`` s later.

    ``pop_due(now)`` returns the items whose release time ``image time + latency`` (fixed when pushed) is at
    most ``now``; an item waits for the ones pushed before it (so the stamps leave in order).
    """

    def __init__(self) -> None:
        self._queue: deque[tuple[float, T]] = deque()

    def __len__(self) -> int:
        return len(self._queue)

    def push(self, release_time: float, item: T) -> None:
        self._queue.append((release_time, item))  # int ns stay exact

    def pop_due(self, now: float, *, strict: bool = False) -> list[T]:
        """Items released at or before ``now`` (``strict``: strictly before), in push order."""
        out: list[T] = []
        q = self._queue
        while q and (q[0][0] < now if strict else q[0][0] <= now):
            out.append(q.popleft()[1])
        return out
