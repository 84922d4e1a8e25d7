"""POSIT, DeMenthon & Davis' pose from orthography and scaling with iterations: the paper's eqs. (8)-(14).

With normalised image coordinates ``x_j = (u_j - u0)/fx``, ``y_j = (v_j - v0)/fy`` and the pose
``P_c = R P_o + t`` whose rotation rows are ``i, j, k`` (eq. (8)), perspective projection is exactly

    P_j . I + x0 = x_j (1 + eps_j),   P_j . J + y0 = y_j (1 + eps_j),   eps_j = P_j . k / Z0    (10)-(12)

with ``I = i / Z0``, ``J = j / Z0``, ``(x0, y0) = (t_x, t_y) / Z0`` and ``Z0 = t_z`` the depth of the object
origin. With ``eps = 0`` these are the scaled orthographic projection (SOP, eq. (3)). Each iteration solves
the two linear least-squares problems for ``[I; x0]`` and ``[J; y0]`` (4 unknowns each, so 4 or more
non-coplanar points), takes the scales ``S1 = |I|``, ``S2 = |J|`` (eq. (13)), ``i = I/S1``, ``j = J/S2``,
``k = i x j`` (eq. (14)), ``Z0 = 1/S`` with ``S = (S1 + S2)/2`` (f = 1 in normalised coordinates) and the
translation ``t = Z0 [x0, y0, 1]`` (eq. (9)), then recomputes ``eps``; it stops when
``max_j |eps_j(n) - eps_j(n-1)| < tolerance``. The rotation ``[i; j; k]`` is finally projected onto SO(3).

The one liberty taken with the paper: the image ``(x0, y0)`` of the reference point (the object origin)
is solved for, as a fourth unknown, instead of being measured; so the reference point need not be a
visible feature (the cube's origin is its centre). With exact features the fixed point is the exact pose.

The iteration is a fixed-point map ``w -> F(w)`` on ``w = k / Z0`` (``eps = P_o w``); with
``accelerate=True`` (default) each new ``w`` mixes the last three updates (Anderson acceleration, type II,
depth 2): with ``g_n = F(w_n) - w_n``, ``gamma = argmin |g_n - dG gamma|`` over the columns ``g_n - g_(n-1)``,
``g_n - g_(n-2)`` of ``dG`` and ``w_(n+1) = F(w_n) - dF gamma`` (``dF`` likewise of F), a multi-secant step on
this 3-D map. The same fixed point and the same stop test, in about a quarter of the plain iteration's
iterations (7 to 9 on random views of the cube, where depth 1 took 17 on average and up to 60: the plain
iteration converges slowly, oscillating, for objects near the edge of the field of view). The least
squares is a Gram-Schmidt QR of the two columns; when the second column is within 1e-10 (relative) of
the first's span only the first is used (depth 1), and the first iteration after the SOP solve is plain.
``accelerate=False`` is the paper's plain iteration.

Implementation note (speed; the results are those of the plain formulation to rounding, see
``test/test_fast_paths.py``): ``[I; x0] = B (x (1 + eps))`` with ``B`` the pseudo-inverse of ``[P_o 1]``
and ``eps = P_o w`` (``w = k / Z0``), so each iteration is ``c + M w`` with ``M = [B diag(x) P_o;
B diag(y) P_o]`` fixed per image. ``B`` and the rows ``B[a, j] P_o[j, b]`` depend only on the model and
the visible subset and are cached (with the camera's normalisation folded in, per camera), so one product
with the pixels gives c and M; the loop then runs on plain floats. The stop test compares ``|g|`` of the
change ``g`` of w against two per-model bounds of ``max_j |P_j . g|`` and evaluates that maximum only when
``|g|`` is between them (about once per solve) and for the reported ``eps_change``. Float64 arrays of a model
already cached with every point visible skip the input checks (they were made when the model was cached; the
image's finiteness is read off the product, whose last row sums the pixels), and the constants of the last call
are reused for the same points and camera; anything else goes through :func:`.geometry.prepare`. The
acceleration's least squares runs without square roots (``b = g.d / d.d``, ``h = e - (d.e / d.d) d``, the
depth-2 test on ``|h|^2 > 1e-20 |e|^2``), the same Gram-Schmidt solve as the QR above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.validation import FLOAT64, FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import BehindCameraError, ConvergenceError, DegenerateConfigurationError, EstimationError
from .geometry import check_not_coplanar, orthonormal_rows_flat, prepare

#: Default stop test on ``max |eps(n) - eps(n-1)|`` (dimensionless) and the iteration cap.
POSIT_TOLERANCE = 1e-9
POSIT_MAX_ITERATIONS = 200


@dataclass(frozen=True)
class PositResult:
    """What POSIT found: the pose, how many iterations it took and how well it reprojects."""

    T_camera_object: FloatArray  # (4,4)
    iterations: int  # eps updates performed (the SOP solve with eps = 0 is iteration 1)
    eps_change: float  # max |eps(n) - eps(n-1)| at the last iteration
    reprojection_rms: float  # px, of the returned pose over the usable points
    n_points: int  # usable points
    converged: bool


class _CameraConstants(NamedTuple):
    """What :func:`posit_solve` needs of one camera for one object model (see :meth:`_ObjectModel.for_camera`)."""

    Gc: FloatArray  # (33, 2n): rows 0-31 give (G xy).ravel() but for the 8 offsets below, row 32 sums the pixels
    ou: float  # u0 / fx
    ov: float  # v0 / fy
    fx: float
    fy: float
    u0: float
    v0: float


class _ObjectModel(NamedTuple):
    """What POSIT precomputes once per object model and set of visible points (DeMenthon's "object matrix")."""

    P_h: FloatArray  # (n, 4) the visible points in homogeneous coordinates [P 1]
    G: FloatArray  # (16, n): rows 0-3 the object matrix B, row 4 + 3a + b holds B[a, j] P[j, b] (see posit_solve)
    rows: tuple[tuple[float, float, float], ...]  # the visible points as Python floats, for the exact stop test
    upper: float  # max_j |P_j . g| <= upper |g| for every g (max_j |P_j|, rounded up)
    lower: float  # max_j |P_j . g| >= lower |g| for every g (sqrt(lambda_min(P^T P) / n), rounded down; may be 0)
    cameras: dict[tuple[float, float, float, float], _CameraConstants]  # see for_camera

    def for_camera(self, fx: float, fy: float, u0: float, v0: float) -> _CameraConstants:
        """The normalisation ``x = (u - u0)/fx``, ``y = (v - v0)/fy`` folded into G, once per camera.

        ``(Gc uv.ravel())[:32]`` is ``(G xy).ravel()`` (the 32 numbers of posit_solve, I and J interleaved) up to
        its offsets ``-(u0/fx) G 1`` (and v0/fy), which are exactly ``-u0/fx`` on the entries of ``B 1 = e_3``
        and ``B P = [I_3; 0]`` (``B [P 1] = I``): 8 subtractions on floats. Row 32 is the sum of the pixels,
        finite exactly when every pixel is (an overflowing sum just takes the checked path)."""
        key = (fx, fy, u0, v0)
        cached = self.cameras.get(key)
        if cached is None:
            G = self.G
            n = G.shape[1]
            blocks = np.zeros((33, 2, n, 2))
            blocks[:16, 0, :, 0] = G / fx
            blocks[:16, 1, :, 1] = G / fy
            blocks[16] = 1.0
            Gc = blocks.reshape(66, 2 * n)[:33].copy()
            Gc.setflags(write=False)
            cached = self.cameras[key] = _CameraConstants(Gc, u0 / fx, v0 / fy, fx, fy, u0, v0)
        return cached


_OBJECT_MODELS: dict[bytes, _ObjectModel] = {}
_CACHE_SIZE = 256


def _object_model(P: FloatArray, mask: NDArray[np.bool_]) -> _ObjectModel:
    """The constants of :func:`posit_solve` for the visible points P (n,3), after the coplanarity check.

    ``B = ([P 1]^T [P 1])^-1 [P 1]^T`` (4, n) is the pseudo-inverse of DeMenthon & Davis' object matrix;
    ``B diag(x) P = sum_j x_j B[:, j] P_j^T``, so the rows ``B[a, j] P[j, b]`` stacked under B give, in one
    product with the normalised image coordinates, both the SOP solution and the matrix of the eps terms.
    The bounds ``lower |g| <= max_j |P_j . g| <= upper |g|`` (the mean of the squares is at most the
    largest, and ``g^T P^T P g >= lambda_min |g|^2``) let the stop test skip the per-point maximum except
    when ``|g|`` is within their ratio of the tolerance; both are widened well past the rounding errors.
    Cached per set of visible points, keyed by the points' bytes (a different model never reuses a stale
    entry); the arrays are read-only.
    """
    key = P.tobytes() + mask.tobytes()
    model = _OBJECT_MODELS.get(key)
    if model is None:
        check_not_coplanar(P, "posit")
        n = len(P)
        P_h = np.empty((n, 4))
        P_h[:, :3] = P
        P_h[:, 3] = 1.0
        B = np.linalg.solve(P_h.T @ P_h, P_h.T)
        G = np.concatenate([B, (B[:, None, :] * P.T[None, :, :]).reshape(12, n)])
        ev = np.linalg.eigvalsh(P.T @ P)
        upper = float(np.sqrt(np.einsum("ij,ij->i", P, P)).max()) * (1.0 + 1e-9)
        lower_sq = max(float(ev[0]) - 1e-13 * float(ev[2]), 0.0) / n
        lower = max(math.sqrt(lower_sq) * (1.0 - 1e-9) - 1e-12 * upper, 0.0)
        P_h.setflags(write=False)
        G.setflags(write=False)
        rows = tuple((float(a), float(b), float(c)) for a, b, c in P.tolist())
        model = _ObjectModel(P_h, G, rows, upper, lower, {})
        if len(_OBJECT_MODELS) >= _CACHE_SIZE:
            _OBJECT_MODELS.pop(next(iter(_OBJECT_MODELS)))
        _OBJECT_MODELS[key] = model
    return model


class _Hot(NamedTuple):
    """The constants of the last hot-path call: reused while the object points (by value) and the camera (by
    identity, and by the identity of the fields its constants come from) are the same."""

    P_bytes: bytes  # object_points.tobytes() of a float64 (n, 3) array
    P_shape: tuple[int, int]
    uv_shape: tuple[int, int]
    camera: PinholeCamera
    camera_fields: tuple[object, object, object]  # (focal_length, pixel_size, principal_point), held: ids not reused
    model: _ObjectModel
    constants: _CameraConstants


_HOT: list[_Hot | None] = [None]


def _camera_fields(camera: PinholeCamera) -> tuple[object, object, object]:
    return camera.focal_length, camera.pixel_size, camera.principal_point


def _hot_constants(
    object_points: ArrayLike, image_points: ArrayLike, camera: PinholeCamera
) -> tuple[_ObjectModel, _CameraConstants] | None:
    """The cached model and camera constants when both inputs are the hot path's, else None (then :func:`prepare`
    checks them).

    The hot path: float64 arrays, the object points (n, 3) a model already checked and cached with every point
    visible, the image points (n, 2) (their finiteness is checked on the product's row 32 by the caller). The
    last call's constants are reused when the points have the same bytes and the camera is the same object with
    the same field objects (a frozen dataclass; a camera made by ``dataclasses.replace`` or a changed field
    looks its constants up again, by value).
    """
    if not (
        type(object_points) is np.ndarray
        and type(image_points) is np.ndarray
        and object_points.dtype is FLOAT64
        and image_points.dtype is FLOAT64
    ):
        return None
    hot = _HOT[0]
    P_bytes = object_points.tobytes()
    if (
        hot is not None
        and camera is hot.camera
        and P_bytes == hot.P_bytes
        and object_points.shape == hot.P_shape
        and image_points.shape == hot.uv_shape
    ):
        fl, ps, pp = hot.camera_fields
        if camera.focal_length is fl and camera.pixel_size is ps and camera.principal_point is pp:
            return hot.model, hot.constants
    shape = object_points.shape
    if not (len(shape) == 2 and shape[1] == 3 and image_points.shape == (shape[0], 2)):
        return None
    n = shape[0]
    model = _OBJECT_MODELS.get(P_bytes + b"\x01" * n)  # the key of _object_model with every point visible
    if model is None:
        return None
    u0, v0 = camera.principal_point
    constants = model.for_camera(camera.fx, camera.fy, u0, v0)
    _HOT[0] = _Hot(P_bytes, (n, 3), (n, 2), camera, _camera_fields(camera), model, constants)
    return model, constants


def _eps_change(rows: tuple[tuple[float, float, float], ...], g0: float, g1: float, g2: float) -> float:
    """``max_j |P_j . g|``: the largest change of the eps terms for the change g of ``w = k / Z0``."""
    return max([abs(px * g0 + py * g1 + pz * g2) for px, py, pz in rows])


def posit_solve(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    *,
    tolerance: float = POSIT_TOLERANCE,
    max_iterations: int = POSIT_MAX_ITERATIONS,
    accelerate: bool = True,
    raise_on_failure: bool = True,
    diagnostics: bool = True,
) -> PositResult:
    """POSIT (eqs. (8)-(14)) on the usable image points: ``T_camera_object`` and its diagnostics.

    Needs 4 or more visible, non-coplanar points (NaN rows are skipped). Raises
    :class:`NotEnoughPointsError`, :class:`DegenerateConfigurationError`, :class:`BehindCameraError`
    (a point at z <= 0 in the result), or :class:`ConvergenceError` when the eps change is still above
    ``tolerance`` after ``max_iterations`` (with ``raise_on_failure=False`` a non-converged result is
    returned with ``converged=False`` instead; the other errors are always raised). ``diagnostics=False``
    skips what is only reported, ``reprojection_rms`` and (when converged) ``eps_change`` (both NaN then), for
    callers that use only the pose; every check (convergence, the depth check) is made either way.
    """
    return PositResult(
        *_posit(object_points, image_points, camera, tolerance, max_iterations, accelerate, raise_on_failure,
                diagnostics)
    )  # fmt: skip


_Solved = tuple[FloatArray, int, float, float, int, bool]  # the fields of PositResult


def _posit(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    tolerance: float,
    max_iterations: int,
    accelerate: bool,
    raise_on_failure: bool,
    diagnostics: bool,
) -> _Solved:
    """:func:`posit_solve` with its result as a tuple of :class:`PositResult`'s fields (what :func:`posit` needs
    without the record)."""
    if not (tolerance is POSIT_TOLERANCE and max_iterations is POSIT_MAX_ITERATIONS):  # (the defaults are valid)
        if not (tolerance > 0 and math.isfinite(tolerance)):
            raise EstimationError(f"posit tolerance: expected a finite value > 0, got {tolerance}")
        if int(max_iterations) < 1:
            raise EstimationError(f"posit max_iterations: expected >= 1, got {max_iterations}")
    hot = _hot_constants(object_points, image_points, camera)
    uv: FloatArray
    vals: list[float] | None = None
    if hot is not None:
        model, constants = hot
        uv = image_points  # type: ignore[assignment]  # a float64 ndarray (n, 2): checked by _hot_constants
        vals = constants.Gc.dot(uv.reshape(-1)).tolist()
        if not math.isfinite(vals[32]):  # a NaN row (a hidden point) or a bad pixel: the checked path decides
            vals = None
    if vals is None:  # not the hot path: the full checks (and their messages), then the model of the visible set
        P, uv, mask = prepare(object_points, image_points, 4, "posit")
        model = _object_model(P, mask)
        u0, v0 = camera.principal_point
        constants = model.for_camera(camera.fx, camera.fy, u0, v0)
        vals = constants.Gc.dot(uv.reshape(-1)).tolist()
    n = len(model.rows)
    # [I; x0] = c_I + M_I w and [J; y0] = c_J + M_J w with c = B x (the SOP solve, eps = 0) and
    # M_I = B diag(x) P (M_J likewise with y), x, y the normalised image coordinates: all 32 numbers in one
    # product with the pixels (the normalisation folded into the cached matrix; its offsets, the 8 entries of
    # -(u0/fx, v0/fy) (B 1, B P), subtracted here), then plain floats.
    (
        i0, j0, i1, j1, i2, j2, i3, j3,
        a00, b00, a01, b01, a02, b02, a10, b10, a11, b11, a12, b12,
        a20, b20, a21, b21, a22, b22, a30, b30, a31, b31, a32, b32, _,
    ) = vals  # fmt: skip
    ou, ov = constants.ou, constants.ov
    i3 -= ou
    j3 -= ov
    a00 -= ou
    a11 -= ou
    a22 -= ou
    b00 -= ov
    b11 -= ov
    b22 -= ov
    # Stop test max_j |P_j . g| < tolerance: certainly met when upper |g| < tolerance, certainly not when
    # lower |g| >= tolerance; only in between is the per-point maximum needed (compared on |g|^2).
    q = tolerance / model.upper
    surely_met = q * q
    q = tolerance / model.lower if model.lower > 0 else math.inf
    surely_not = q * q
    rows = model.rows
    sqrt = math.sqrt
    Ix, Iy, Iz, Jx, Jy, Jz = i0, i1, i2, j0, j1, j2  # the SOP solve: eps(0) = 0
    w0 = w1 = w2 = 0.0  # w = k / Z0 that went into this solve, eps = P w (eps(0) = 0)
    pf0 = pf1 = pf2 = pg0 = pg1 = pg2 = 0.0  # last (F(w), F(w) - w) for the acceleration
    qf0 = qf1 = qf2 = qg0 = qg1 = qg2 = 0.0  # the one before
    n_prev = 0  # previous updates to mix with, at most 2 (0 when not accelerating)
    change = math.inf
    iterations = 0
    converged = False
    s1 = s2 = 1.0
    last = int(max_iterations)
    for iterations in range(1, last + 1):
        s1 = sqrt(Ix * Ix + Iy * Iy + Iz * Iz)
        s2 = sqrt(Jx * Jx + Jy * Jy + Jz * Jz)
        # k = i x j = (I x J) / (S1 S2); eps_j = P_j . k / Z0 with 1/Z0 = S = (S1 + S2)/2 (eqs. (12)-(14))
        kx, ky, kz = Iy * Jz - Iz * Jy, Iz * Jx - Ix * Jz, Ix * Jy - Iy * Jx
        nk = sqrt(kx * kx + ky * ky + kz * kz)
        if not nk > 1e-9 * s1 * s2:  # false too for a zero or non-finite scale (then nk is 0 or NaN)
            if not (s1 > 0 and s2 > 0 and math.isfinite(s1 + s2)):
                raise DegenerateConfigurationError(f"posit: the SOP solve gave a zero scale (S1 = {s1}, S2 = {s2})")
            raise DegenerateConfigurationError("posit: i and j came out parallel (degenerate image)")
        h = 0.5 * (s1 + s2) / nk
        f0, f1, f2 = kx * h, ky * h, kz * h  # F(w): the w of the new eps
        g0, g1, g2 = f0 - w0, f1 - w1, f2 - w2
        gg = g0 * g0 + g1 * g1 + g2 * g2
        if gg < surely_not and (gg < surely_met or _eps_change(rows, g0, g1, g2) < tolerance):
            change = _eps_change(rows, g0, g1, g2) if diagnostics else math.nan  # max_j |eps_j(n) - eps_j(n-1)|
            converged = True
            break
        if iterations == last:
            change = _eps_change(rows, g0, g1, g2)
            break
        if n_prev:
            # Anderson mixing (type II, depth 2): gamma = argmin |g - [d, e] gamma| over the columns d = g - g_(n-1),
            # e = g - g_(n-2), by Gram-Schmidt without square roots; then w = F - [F - F_(n-1), F - F_(n-2)] gamma
            d0 = g0 - pg0
            d1 = g1 - pg1
            d2 = g2 - pg2
            dd = d0 * d0 + d1 * d1 + d2 * d2
            if dd > 0:
                if n_prev == 2:
                    e0 = g0 - qg0
                    e1 = g1 - qg1
                    e2 = g2 - qg2
                    de = d0 * e0 + d1 * e1 + d2 * e2
                    r = de / dd
                    h0 = e0 - r * d0
                    h1 = e1 - r * d1
                    h2 = e2 - r * d2
                    hh = h0 * h0 + h1 * h1 + h2 * h2
                    if hh > 1e-20 * (hh + r * de):  # |h|^2 > 1e-20 |e|^2, as |e|^2 = |h|^2 + (d.e)^2 / d.d
                        b2 = (g0 * h0 + g1 * h1 + g2 * h2) / hh
                        b1 = (g0 * d0 + g1 * d1 + g2 * d2 - de * b2) / dd
                        w0 = f0 - b1 * (f0 - pf0) - b2 * (f0 - qf0)
                        w1 = f1 - b1 * (f1 - pf1) - b2 * (f1 - qf1)
                        w2 = f2 - b1 * (f2 - pf2) - b2 * (f2 - qf2)
                    else:
                        b1 = (g0 * d0 + g1 * d1 + g2 * d2) / dd
                        w0 = f0 - b1 * (f0 - pf0)
                        w1 = f1 - b1 * (f1 - pf1)
                        w2 = f2 - b1 * (f2 - pf2)
                else:
                    b1 = (g0 * d0 + g1 * d1 + g2 * d2) / dd
                    w0 = f0 - b1 * (f0 - pf0)
                    w1 = f1 - b1 * (f1 - pf1)
                    w2 = f2 - b1 * (f2 - pf2)
            else:
                w0 = f0
                w1 = f1
                w2 = f2
            n_prev = 2
        else:
            w0 = f0
            w1 = f1
            w2 = f2
            n_prev = int(accelerate)
        qf0 = pf0
        qf1 = pf1
        qf2 = pf2
        qg0 = pg0
        qg1 = pg1
        qg2 = pg2
        pf0 = f0
        pf1 = f1
        pf2 = f2
        pg0 = g0
        pg1 = g1
        pg2 = g2
        Ix = i0 + a00 * w0 + a01 * w1 + a02 * w2
        Iy = i1 + a10 * w0 + a11 * w1 + a12 * w2
        Iz = i2 + a20 * w0 + a21 * w1 + a22 * w2
        Jx = j0 + b00 * w0 + b01 * w1 + b02 * w2
        Jy = j1 + b10 * w0 + b11 * w1 + b12 * w2
        Jz = j2 + b20 * w0 + b21 * w1 + b22 * w2
    if not converged and raise_on_failure:
        raise ConvergenceError(
            f"posit: expected max|eps(n) - eps(n-1)| < {tolerance:g} within {max_iterations} iterations, "
            f"got {change:.3g} after {iterations}"
        )
    # The pose of the last linear solve: the one whose eps changed by less than the tolerance.
    z0 = 2.0 / (s1 + s2)
    x0 = (i3 + a30 * w0 + a31 * w1 + a32 * w2) * z0
    y0 = (j3 + b30 * w0 + b31 * w1 + b32 * w2) * z0
    c1, c2 = 1.0 / s1, 1.0 / s2
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = orthonormal_rows_flat(
        Ix * c1, Iy * c1, Iz * c1, Jx * c2, Jy * c2, Jz * c2
    )
    T_camera_object = np.fromiter(
        (r00, r01, r02, x0, r10, r11, r12, y0, r20, r21, r22, z0, 0.0, 0.0, 0.0, 1.0), FLOAT64, 16
    ).reshape(4, 4)
    # the depth check and the reprojection RMS (eq. (2) of the returned pose) per point, on floats
    min_depth = camera.min_depth
    if not diagnostics:
        # depth r_2 . P_j + z0 >= z0 - |P_j| (r_2 a unit row): the per-point check only when that bound is not met
        if z0 - model.upper <= min_depth:
            if min([r20 * px + r21 * py + r22 * pz for px, py, pz in rows]) + z0 <= min_depth:
                _behind_camera(model, r20, r21, r22, z0)
        return T_camera_object, iterations, change, math.nan, n, converged
    fx, fy, u0, v0 = constants.fx, constants.fy, constants.u0, constants.v0
    sq = 0.0
    for (px, py, pz), (u, v) in zip(rows, uv.reshape(n, 2).tolist(), strict=True):
        zc = r20 * px + r21 * py + r22 * pz + z0
        if zc <= min_depth:
            _behind_camera(model, r20, r21, r22, z0)
        du = u0 + fx * ((r00 * px + r01 * py + r02 * pz + x0) / zc) - u
        dv = v0 + fy * ((r10 * px + r11 * py + r12 * pz + y0) / zc) - v
        sq += du * du + dv * dv
    rms = math.sqrt(sq / n)
    return T_camera_object, iterations, change, rms, n, converged


def _behind_camera(model: _ObjectModel, r20: float, r21: float, r22: float, z0: float) -> None:
    """Raise :class:`BehindCameraError` with the depths (m) of the model's points in the solved pose."""
    depths = (model.P_h[:, :3] @ np.array([r20, r21, r22]) + z0).tolist()
    raise BehindCameraError(
        f"posit: expected every object point in front of the camera in the solved pose, got depths "
        f"{np.round(depths, 4).tolist()} m"
    )


def posit(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    *,
    tolerance: float = POSIT_TOLERANCE,
    max_iterations: int = POSIT_MAX_ITERATIONS,
) -> FloatArray:
    """``T_camera_object`` (4,4) by POSIT; see :func:`posit_solve` for the method, the errors and diagnostics."""
    return _posit(object_points, image_points, camera, tolerance, max_iterations, True, True, False)[0]
