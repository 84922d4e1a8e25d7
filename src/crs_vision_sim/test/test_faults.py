"""Each fault of crs_vision_sim.faults against its definition: rates, sizes, order, the side it acts on; seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binomtest

from crs_common.se3 import euler_to_T
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.faults import (
    FAULT_NAMES,
    DelayLine,
    FaultError,
    FaultInjector,
    Faults,
    configured_hand_eye,
    estimator_camera,
)
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
T_C_O = euler_to_T([0.01, -0.02, 0.45, 0.2, -0.1, 0.3])
UV = image_features(CAM, T_C_O, CUBE_POINTS)


def test_the_names_are_those_of_the_issue_and_all_off_by_default() -> None:
    assert FAULT_NAMES == (
        "outlier_probability", "outlier_px", "drop_probability", "latency", "occlusion_probability",
        "focal_error", "principal_point_error", "hand_eye_error",
    )  # fmt: skip
    f = Faults()
    assert list(f.to_dict()) == list(FAULT_NAMES)
    assert not f.image_faults and f.latency == 0 and f.focal_error == 0 and f.hand_eye_error == (0.0,) * 6
    out = FaultInjector(f, 3).apply(UV)
    assert not out.dropped and np.array_equal(out.image_points, UV)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"outlier_prob": 0.1}, "unknown field(s) outlier_prob; valid fields: outlier_probability"),
        ({"drop_probability": 1.5}, "faults.drop_probability: expected a value in [0, 1], got 1.5"),
        ({"latency": -0.1}, "faults.latency: expected a value in [0, 10]"),
        ({"outlier_px": float("nan")}, "faults.outlier_px: expected a finite number"),
        ({"hand_eye_error": [0, 0, 0]}, "faults.hand_eye_error: expected a list of 6 numbers"),
        ({"focal_error": "2%"}, "faults.focal_error: expected a finite number, got '2%'"),
    ],
)
def test_invalid_faults_are_rejected_naming_the_field(data: dict[str, object], needle: str) -> None:
    with pytest.raises(FaultError) as info:
        Faults.from_dict(data)
    assert needle in str(info.value)


def _frames(faults: Faults, n: int, seed: int = 7) -> list:  # type: ignore[type-arg]
    inj = FaultInjector(faults, seed)
    return [inj.apply(UV) for _ in range(n)]


def test_outliers_have_the_rate_and_exactly_the_size_asked_for() -> None:
    frames = _frames(Faults(outlier_probability=0.1, outlier_px=50.0), 2000)
    mask = np.array([f.outliers for f in frames])
    assert binomtest(int(mask.sum()), mask.size, 0.1).pvalue > 1e-3
    d = np.array([np.linalg.norm(f.image_points - UV, axis=1) for f in frames])
    np.testing.assert_allclose(d[mask], 50.0, rtol=1e-12)  # the displacement is exactly outlier_px
    assert np.all(d[~mask] == 0.0)  # the other points are untouched
    angles = np.concatenate([np.arctan2(*(f.image_points - UV)[f.outliers].T[::-1]) for f in frames])
    assert abs(np.mean(np.cos(angles))) < 0.1 and abs(np.mean(np.sin(angles))) < 0.1  # uniform direction


def test_drops_and_occlusions_have_their_rates() -> None:
    frames = _frames(Faults(drop_probability=0.3, occlusion_probability=0.2), 3000)
    dropped = sum(f.dropped for f in frames)
    assert binomtest(dropped, len(frames), 0.3).pvalue > 1e-3
    occ = np.array([f.occluded for f in frames])
    assert binomtest(int(occ.sum()), occ.size, 0.2).pvalue > 1e-3
    for f in frames:
        assert np.isnan(f.image_points[f.occluded]).all() and np.isfinite(f.image_points[~f.occluded]).all()


def test_a_point_not_visible_is_neither_occluded_nor_an_outlier() -> None:
    uv = UV.copy()
    uv[[1, 5]] = np.nan
    inj = FaultInjector(Faults(outlier_probability=1.0, occlusion_probability=0.5), 0)
    for _ in range(50):
        out = inj.apply(uv)
        assert not out.occluded[[1, 5]].any() and not out.outliers[[1, 5]].any()
        assert not (out.occluded & out.outliers).any()


def test_seeded_reproducible_and_nested_across_levels() -> None:
    a = _frames(Faults(outlier_probability=0.05), 300, seed=11)
    b = _frames(Faults(outlier_probability=0.05), 300, seed=11)
    c = _frames(Faults(outlier_probability=0.20), 300, seed=11)
    assert all(np.array_equal(x.image_points, y.image_points) for x, y in zip(a, b, strict=True))
    # the same draws at every level: the outliers at 5 % are outliers at 20 % too, displaced the same way
    for lo, hi in zip(a, c, strict=True):
        assert not (lo.outliers & ~hi.outliers).any()
        np.testing.assert_array_equal(lo.image_points[lo.outliers], hi.image_points[lo.outliers])
    d = _frames(Faults(outlier_probability=0.05), 300, seed=12)
    assert any(not np.array_equal(x.outliers, y.outliers) for x, y in zip(a, d, strict=True))


def test_the_fault_generator_leaves_the_pixel_noise_stream_alone() -> None:
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    inj = FaultInjector(Faults(outlier_probability=0.5, drop_probability=0.5), 5)
    for _ in range(20):
        clean = image_features(CAM, T_C_O, CUBE_POINTS, pixel_noise=1.0, rng=rng_a)
        noisy = image_features(CAM, T_C_O, CUBE_POINTS, pixel_noise=1.0, rng=rng_b)
        out = inj.apply(noisy)
        np.testing.assert_array_equal(out.image_points[~out.outliers], clean[~out.outliers])


def test_calibration_errors_change_the_estimators_camera_only() -> None:
    f = Faults(focal_error=0.02, principal_point_error=3.0)
    told = estimator_camera(CAM, f)
    assert told.fx == pytest.approx(CAM.fx * 1.02) and told.fy == pytest.approx(CAM.fy * 1.02)
    assert told.principal_point == (643.0, 515.0) and told.resolution == CAM.resolution
    assert CAM.fx == 600.0 and CAM.principal_point == (640.0, 512.0)  # the simulated camera is untouched
    assert estimator_camera(CAM, Faults()) is CAM
    # the told camera reprojects the true image with the error the definition says: u' - u0' = 1.02 (u - u0)
    P_c = CUBE_POINTS @ T_C_O[:3, :3].T + T_C_O[:3, 3]
    np.testing.assert_allclose(told.project(P_c) - (643.0, 515.0), 1.02 * (CAM.project(P_c) - (640.0, 512.0)))


def test_hand_eye_error_is_configured_minus_true() -> None:
    true = (0.01, 0.0, 0.02, 0.0, 0.1, 0.0)
    err = (0.002, -0.001, 0.0, math.radians(1.0), 0.0, -0.01)
    told = configured_hand_eye(true, Faults(hand_eye_error=err))
    np.testing.assert_allclose(np.subtract(told, true), err, atol=1e-15)
    with pytest.raises(FaultError, match="hand_eye: expected 6 finite numbers"):
        configured_hand_eye([0, 0], Faults())


def test_delay_line_releases_in_order_after_the_latency() -> None:
    line: DelayLine[int] = DelayLine()
    latency = 100
    for k, t in enumerate((0, 33, 66, 100)):
        line.push(t + latency, k)
    assert line.pop_due(99) == []
    assert line.pop_due(100) == [0]
    assert line.pop_due(165) == [1]
    assert line.pop_due(166, strict=True) == []
    assert line.pop_due(300) == [2, 3] and len(line) == 0
    # a later item with an earlier release (latency lowered) waits for the ones before it: order is kept
    line.push(500, 7)
    line.push(400, 8)
    assert line.pop_due(450) == [] and line.pop_due(500) == [7, 8]


def test_a_frame_without_faults_leaves_the_generator_where_drawing_it_would():
    # the no-fault fast path skips the frame's draws: the frames after a switch to faults are those of an injector
    # that drew every frame
    uv = np.array([[100.0 + j, 200.0 + j] for j in range(8)])
    uv[3] = np.nan
    fast, drawn = FaultInjector(Faults(), seed=7), FaultInjector(Faults(outlier_px=0.0, outlier_probability=1.0), 7)
    for _ in range(5):
        a, b = fast.apply(uv), drawn.apply(uv)  # outlier_px 0: every draw made, no point moved
        np.testing.assert_array_equal(a.image_points, b.image_points)
        assert a.dropped is b.dropped is False and not a.occluded.any() and not a.outliers.any()
    faulty = Faults(drop_probability=0.3, occlusion_probability=0.3, outlier_probability=0.3)
    fast.faults = drawn.faults = faulty
    for _ in range(20):
        a, b = fast.apply(uv), drawn.apply(uv)
        np.testing.assert_array_equal(a.image_points, b.image_points)
        assert (a.dropped, a.occluded.tolist(), a.outliers.tolist()) == (b.dropped, b.occluded.tolist(),
                                                                          b.outliers.tolist())  # fmt: skip
    assert fast.frames == drawn.frames == 25 and (fast.dropped, fast.outliers) == (drawn.dropped, drawn.outliers)
