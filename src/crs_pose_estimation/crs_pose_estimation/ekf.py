"""Extended Kalman filter of the paper's eqs. (15)-(23): pose of the object in the camera frame and its rates.

State (eq. (15)), in this order: ``w = [X, dX, Y, dY, Z, dZ, phi, dphi, alpha, dalpha, psi, dpsi]``: the
translation of ``T_camera_object`` (m) and its ZYX Euler angles of eq. (1), ``R = Rz(phi) Ry(alpha) Rx(psi)``
(rad), each followed by its rate (m/s, rad/s). ``covariance`` (12,12) is over that vector. Inside, the
filter holds the angles in a local chart (below): the same ZYX angles, of ``R_camera_object R_ref^T``.

Model (eq. (16)): constant velocity, ``A`` block-diagonal with blocks ``[[1, dt], [0, 1]]``, dt from the
stamps (variable; dt <= 0 is an error). The process noise is white acceleration: per coordinate with a
power spectral density q (m^2/s^3 for the translation, rad^2/s^3 for the angles),
``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``, so the filter expects velocity changes of about
``sqrt(q dt)`` per step.

Measurement (eq. (17)): the pixels ``(u_j, v_j)`` of every visible point (any subset of 3 or more; NaN
rows are skipped), with independent noise of ``pixel_sigma`` px: ``R = pixel_sigma^2 I``. The Jacobian
(eq. (20)) is analytic: ``du = fx/Z (dX - (X/Z) dZ)``, ``dv = fy/Z (dY - (Y/Z) dZ)`` with ``dP_c/dt = I``
and ``dP_c/d(phi, alpha, psi)`` from the closed-form derivatives of R, all points in one product (equal
to :func:`.geometry.pose_jacobian` times ``E(phi, alpha)`` of :func:`crs_common.se3.euler_rate_matrix`). The
gain and update are eqs. (21)-(22), ``[K^T | S^-1 nu]`` from one Cholesky solve (LAPACK ``posv``, no explicit
inverse); the covariance update (eq. (23)) is ``P - (P C^T) K^T``, which for this gain equals the Joseph form
``(I - KC) P (I - KC)^T + K R K^T`` (``K S K^T = K (P C^T)^T``; tested against it), and is symmetrised.
Angles are wrapped into [-pi, pi) after every update (the measurement function is 2 pi periodic, so wrapping
changes nothing else).

The paper's tuning "r = 1000, q = 0.01" has no units. Our reading, available as
:meth:`PoseEKF.with_paper_tuning`: ``R = r I`` in px^2 (a pixel noise of sqrt(1000) = 31.6 px) and a
discrete ``Q = q I`` added at every prediction to all 12 states in their own units (m^2, (m/s)^2, rad^2,
(rad/s)^2). It trusts the images very little, so it smooths heavily and lags; the defaults here are
instead the physical ones: the actual pixel noise and the white-acceleration densities above.

Local chart (no gimbal lock). The ZYX angles of eq. (1) are singular at alpha = +-pi/2 (phi and psi
are then not separate, and their rates blow up as ``1/cos alpha``), where a constant-rate model of the
global angles lags and the gate then locks the filter out. The filter therefore keeps the paper's model
(12 states, ZYX angles and their rates, constant velocity, pixel measurements) in a *local chart*: the
state's angles ``theta_c`` are the ZYX angles of ``R_camera_object R_ref^T``, so ``R_camera_object =
R(theta_c) R_ref`` (a left, camera-frame chart), for a reference rotation ``R_ref`` that is moved onto the
estimate (``R_ref <- R(theta_c) R_ref``, ``theta_c <- 0``) whenever ``max|theta_c|`` exceeds
``recentre_threshold`` (0: after every update: a multiplicative, error-state EKF in Euler coordinates). A
chart change keeps the rotation and its camera-frame angular velocity ``w = E(theta_c) dtheta_c``
(:func:`crs_common.se3.euler_rate_matrix`), so the rates map by ``D = E(theta_b)^-1 E(theta_a)`` and the
covariance by the Jacobian of the whole map (:func:`chart_change_jacobian`): ``D`` on the angles and on
the rates, and ``L = d(rates_b)/d(theta_a)`` between them. In the chart, the measurement is eq. (17) of the
rotated model points ``R_ref P_o``, so the Jacobian and update are those of the paper unchanged.
The default threshold, 0.3 rad, keeps ``cos(alpha_c) >= 0.95`` and costs a re-centring (about 20 us) only
every few degrees; with 0 every update re-centres. The model's own motion is then a constant rate of the
chart's angles: a constant angular velocity ``w`` is tracked with a lag that grows like ``|w|^2`` (1e-5 rad
at 0.05 rad/s with the default tuning, below 1e-6 at 0.01 rad/s), at any attitude.
What callers see keeps its meaning: :attr:`PoseEKF.state`, :attr:`PoseEKF.covariance` and
:attr:`PoseEKF.pose_covariance` are over the global ZYX angles of ``T_camera_object`` (and their rates),
converted from the chart by the same Jacobian; they are ill-conditioned near gimbal lock (variances of phi
and psi grow like ``1/cos^2 alpha``) and undefined (inf/NaN) exactly there, as those coordinates are.
:attr:`PoseEKF.pose_covariance_fixed_axes` (rotations about the fixed camera axes, the
``PoseWithCovariance`` convention) and :attr:`PoseEKF.chart_state` / :attr:`PoseEKF.chart_covariance`
are defined everywhere.

Per-point gate (outliers). Before the update each point j is tested on its own innovation: ``d_j =
nu_j^T S_jj^-1 nu_j`` with ``S_jj`` the (2,2) block of the innovation covariance ``S = C P C^T + R`` is
chi-square with 2 degrees of freedom for a point that fits the model, so a point with ``d_j`` above the
quantile ``point_gate_probability`` (``-2 ln(1 - p)``; 27.6 at the default ``1 - 1e-6``) is an outlier and
left out of this update (``point_mask`` says which points were used, ``gated_points`` how many were left
out). The update then uses the remaining points (the sub-blocks of S, one more LU solve); with fewer than
``min_points`` left the whole frame is rejected. ``point_gate_probability=None`` turns the per-point gate off.

Health: ``innovation`` (2m,) px is ``z - G(w_pred)`` over the points used and ``nis = innovation^T S^-1
innovation`` (chi-square with 2m degrees of freedom when the filter is consistent, so its mean should be
2m). An update whose NIS exceeds the chi-square quantile ``gate_probability`` is rejected (the whole
frame disagrees): the state stays at the prediction, ``rejected`` is True and ``consecutive_rejections``
counts the rejections in a row (0 after an accepted update), so that a caller can tell a single outlier
frame from a lost filter (gate lock-out) and re-initialise it (:class:`.estimator.EkfEstimator` does).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dgesv
from scipy.special import gammaincinv  # chi2.ppf without importing scipy.stats (~1.5 CPU-s per process)

from crs_common.se3 import (
    euler_rate_matrix,
    euler_rate_matrix_derivative,
    euler_rate_matrix_inverse,
    euler_zyx,
    make_T,
    rotation_zyx,
    rotation_zyx_rows,
)
from crs_common.validation import FLOAT64, FloatArray
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS

from .errors import BehindCameraError, EstimationError, NotEnoughPointsError, TimestampError
from .geometry import check_object_points, usable_mask

#: Internal order [pose (6); rates (6)] to eq. (15) order: EQ15_FROM_INTERNAL[k] is the internal index of state k.
EQ15_FROM_INTERNAL = np.array([0, 6, 1, 7, 2, 8, 3, 9, 4, 10, 5, 11])
#: Names of the eq. (15) states, in order.
STATE_NAMES = ("x", "dx", "y", "dy", "z", "dz", "phi", "dphi", "alpha", "dalpha", "psi", "dpsi")

#: Default tuning (physical units); see the module docstring.
DEFAULT_PIXEL_SIGMA = 1.0  # px
DEFAULT_TRANSLATION_ACCEL_PSD = 1e-3  # m^2/s^3
#: rad^2/s^3, of the chart's angles (about the camera axes at its centre, isotropic). Was 1e-2 on the global ZYX
#: angles, whose noise E q E^T about the camera axes is anisotropic (eigenvalues q (1, 1 +- sin alpha)); 8.5e-3
#: keeps the benchmark's noise-free lag and gives equal or lower RMSE at 0.5-2 px (see BENCHMARK.md).
DEFAULT_ROTATION_ACCEL_PSD = 8.5e-3
DEFAULT_INITIAL_POSE_SIGMA = (0.05, 0.05, 0.05, 0.2, 0.2, 0.2)  # m, rad (reset from a pose without covariance)
DEFAULT_INITIAL_RATE_SIGMA = (0.2, 0.2, 0.2, 0.5, 0.5, 0.5)  # m/s, rad/s
DEFAULT_GATE_PROBABILITY = 1.0 - 1e-6
#: Per-point gate: a point whose own innovation is beyond this chi-square (2 dof) quantile is left out.
DEFAULT_POINT_GATE_PROBABILITY = 1.0 - 1e-6
#: max|theta_c| (rad) beyond which the chart is re-centred onto the estimate (0: after every update)
DEFAULT_RECENTRE_THRESHOLD = 0.3
#: Paper's values (units not stated there), see :meth:`PoseEKF.with_paper_tuning`.
PAPER_R = 1000.0
PAPER_Q = 0.01


def chart_change_jacobian(
    theta_a: ArrayLike, rate_a: ArrayLike, theta_b: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rates and Jacobians of a change of ZYX chart that keeps the rotation: ``(rate_b, D, L)``.

    Two charts ``R = R(theta_a) R_a = R(theta_b) R_b`` (left charts, fixed references) give the same
    camera-frame angular velocity ``w = E(theta_a) rate_a = E(theta_b) rate_b``, so ``rate_b = D rate_a``
    with ``D = E(theta_b)^-1 E(theta_a) = dtheta_b/dtheta_a``. Differentiating ``E(theta_b(theta_a)) rate_b
    = E(theta_a) rate_a`` gives ``L = d rate_b / d theta_a = E(theta_b)^-1 (M(theta_a, rate_a) - M(theta_b,
    rate_b) D)`` with ``M = d(E rate)/dtheta`` (:func:`euler_rate_matrix_derivative`). The state map
    ``[theta; rate] -> [theta_b; rate_b]`` has the Jacobian ``[[D, 0], [L, D]]``.
    """
    ta = np.asarray(theta_a, dtype=np.float64)
    tb = np.asarray(theta_b, dtype=np.float64)
    ra = np.asarray(rate_a, dtype=np.float64)
    Eb_inv = euler_rate_matrix_inverse(float(tb[0]), float(tb[1]))
    D = Eb_inv @ euler_rate_matrix(float(ta[0]), float(ta[1]))
    rb = D @ ra
    L = Eb_inv @ (euler_rate_matrix_derivative(ta, ra) - euler_rate_matrix_derivative(tb, rb) @ D)
    return rb, D, L


def _chart_jacobian(D: FloatArray, L: FloatArray, n: int = 12) -> FloatArray:
    """The (n,n) Jacobian of a chart change on the internal order ``[t, theta, v, rate]`` (n = 12) or ``[t, theta]``."""
    J = np.eye(n)
    J[3:6, 3:6] = D
    if n == 12:
        J[9:12, 9:12] = D
        J[9:12, 3:6] = L
    return J


class _FullFrame(NamedTuple):
    """Buffers of :meth:`PoseEKF._innovation_and_jacobian` for a frame with every point, and their views."""

    D_flat: FloatArray  # (21 n,) P_h W
    D3: FloatArray  # (n, 3, 7) the same, D of _project
    Z: FloatArray  # (n,) D[:, 2, 0]
    Zb: FloatArray  # (n, 1, 1) the same, to broadcast
    g: FloatArray  # (n, 2, 1) D[:, :2, :1]
    g2: FloatArray  # (n, 2) D[:, :2, 0]
    Dz: FloatArray  # (n, 1, 7) D[:, 2:, :]
    Dxy: FloatArray  # (n, 2, 7) D[:, :2, :]
    Cn3: FloatArray  # (n, 2, 7) [nu | C] by point
    nu2: FloatArray  # (n, 2) its column 0
    Cn: FloatArray  # (2n, 7) [nu | C]
    Cn_T: FloatArray  # (7, 2n)
    nu: FloatArray  # (2n,) Cn[:, 0]


class _CorrectionBuffers(NamedTuple):
    """Buffers of :meth:`PoseEKF._correction` and their views."""

    G: FloatArray  # (7, 7) Cn^T Cn
    G0: FloatArray  # G[0]: [nu.nu, nu^T C]
    G1_T: FloatArray  # G[1:].T
    R_t: FloatArray  # (13, 6)
    R_t6: FloatArray  # R_t[:6]
    R_t_T: FloatArray  # R_t.T (Fortran order for LAPACK)
    A_t: FloatArray  # (6, 6)
    A_t_T: FloatArray  # A_t.T
    KK_t: FloatArray  # (13, 12) [K C P | K nu]^T
    KCP_t: FloatArray  # KK_t[:12]
    K_nu: FloatArray  # KK_t[12]
    K_nu_G0: FloatArray  # (19,) KK_t[12] and G[0], adjacent in one buffer


class PoseEKF:
    """EKF on the 12-state constant-velocity model of eqs. (15)-(23), measuring the pixels of the points.

    ``reset(T_camera_object, stamp)`` starts it at that pose with zero rates; ``update(image_points,
    stamp)`` predicts to ``stamp`` and corrects with the visible points, returning ``T_camera_object``.
    The angles are kept in a local chart re-centred when ``max|theta_c| > recentre_threshold`` rad (see
    the module docstring); ``initial_pose_sigma`` are the standard deviations of the translation (m) and
    of the chart's angles (rad, about the camera axes at the chart's centre).
    """

    def __init__(
        self,
        camera: PinholeCamera,
        object_points: ArrayLike = CUBE_POINTS,
        *,
        pixel_sigma: float = DEFAULT_PIXEL_SIGMA,
        translation_accel_psd: float = DEFAULT_TRANSLATION_ACCEL_PSD,
        rotation_accel_psd: float = DEFAULT_ROTATION_ACCEL_PSD,
        initial_pose_sigma: ArrayLike = DEFAULT_INITIAL_POSE_SIGMA,
        initial_rate_sigma: ArrayLike = DEFAULT_INITIAL_RATE_SIGMA,
        gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
        point_gate_probability: float | None = DEFAULT_POINT_GATE_PROBABILITY,
        discrete_process_noise: float | None = None,
        min_points: int = 3,
        recentre_threshold: float = DEFAULT_RECENTRE_THRESHOLD,
    ) -> None:
        self.camera = camera
        self.object_points = check_object_points(object_points)
        for name, value in (
            ("pixel_sigma", pixel_sigma),
            ("translation_accel_psd", translation_accel_psd),
            ("rotation_accel_psd", rotation_accel_psd),
        ):
            if not (math.isfinite(value) and value >= 0) or (name == "pixel_sigma" and value <= 0):
                raise EstimationError(
                    f"PoseEKF {name}: expected a finite value {'> 0' if name == 'pixel_sigma' else '>= 0'}, got {value}"
                )
        if gate_probability is not None and not 0.0 < gate_probability < 1.0:
            raise EstimationError(
                f"PoseEKF gate_probability: expected None or a value in (0, 1), got {gate_probability}"
            )
        if point_gate_probability is not None and not 0.0 < point_gate_probability < 1.0:
            raise EstimationError(
                f"PoseEKF point_gate_probability: expected None or a value in (0, 1), got {point_gate_probability}"
            )
        if discrete_process_noise is not None and not (
            math.isfinite(discrete_process_noise) and discrete_process_noise >= 0
        ):
            raise EstimationError(
                f"PoseEKF discrete_process_noise: expected None or a finite value >= 0, got {discrete_process_noise}"
            )
        if not (math.isfinite(recentre_threshold) and 0.0 <= recentre_threshold <= 1.0):
            raise EstimationError(
                f"PoseEKF recentre_threshold: expected a chart radius in [0, 1] rad (away from gimbal lock), "
                f"got {recentre_threshold}"
            )
        if int(min_points) < 3:
            raise EstimationError(f"PoseEKF min_points: expected >= 3 (6 pose unknowns), got {min_points}")
        self.pixel_sigma = float(pixel_sigma)
        self.translation_accel_psd = float(translation_accel_psd)
        self.rotation_accel_psd = float(rotation_accel_psd)
        self.initial_pose_sigma = self._sigmas(initial_pose_sigma, "initial_pose_sigma")
        self.initial_rate_sigma = self._sigmas(initial_rate_sigma, "initial_rate_sigma")
        self.gate_probability = gate_probability
        self.point_gate_probability = point_gate_probability
        #: d_j threshold of the per-point gate: the chi-square (2 dof) quantile, -2 ln(1 - p)
        self._point_gate = math.inf if point_gate_probability is None else -2.0 * math.log1p(-point_gate_probability)
        self.discrete_process_noise = discrete_process_noise
        self.min_points = int(min_points)
        self.recentre_threshold = float(recentre_threshold)
        self._psd = np.array([self.translation_accel_psd] * 3 + [self.rotation_accel_psd] * 3)
        # Q = q_basis @ (dt^3/3, dt^2/2, dt): each coordinate's density on its [pp, pv; vp, vv] entries
        i6 = np.arange(6)
        q_basis = np.zeros((12, 12, 3))
        q_basis[i6, i6, 0] = self._psd
        q_basis[i6, i6 + 6, 1] = self._psd
        q_basis[i6 + 6, i6, 1] = self._psd
        q_basis[i6 + 6, i6 + 6, 2] = self._psd
        self._q_basis = q_basis.reshape(144, 3)
        self._q_discrete = None if discrete_process_noise is None else float(discrete_process_noise) * np.eye(12)
        n_obj = len(self.object_points)
        self._P_h = np.empty((n_obj, 4))  # [P_o 1], so that one product gives the points and their derivatives
        self._P_h[:, :3] = self.object_points
        self._P_h[:, 3] = 1.0
        self._P_h_chart = self._P_h.copy()  # [R_ref P_o 1]: the model points seen in the chart
        self._R_ref = np.eye(3)
        self._R_ref_rows = self._R_ref.tolist()
        self._pixel_var = self.pixel_sigma**2
        self._pixel_var_eye6 = self._pixel_var * np.eye(6)
        self._rhs_t = np.zeros((13, 7))  # right-hand sides of _correction, transposed: [:12, 1:] written per call
        self._rhs_t[12, 0] = 1.0
        self._cov_map = np.eye(6)  # pose_covariances' block-diagonal map: its rotation block written per call
        self._all_points = np.ones(n_obj, dtype=bool)  # point_mask of a frame with every point used (read-only)
        self._all_points.setflags(write=False)
        self._all_points_shape = (n_obj, 2) if self.min_points <= n_obj else ()  # () : no fast path
        self._eye12 = np.eye(12)
        cx, cy = camera.principal_point
        self._intrinsics = (float(camera.fx), float(camera.fy), float(cx), float(cy))
        # W (4, 21) of _measure, [b, 7 c + k]: the constant entries set here (d/dt of K P_c: K's columns), the
        # pose-dependent ones at _W_index (in the order _measure writes them)
        W = np.zeros((4, 3, 7))
        W[3, :, 1:4] = [[camera.fx, 0.0, cx], [0.0, camera.fy, cy], [0.0, 0.0, 1.0]]  # d(K t)/dt = K
        index = []
        for b in range(3):
            index += [(b, 0, 0), (b, 0, 4), (b, 0, 5)] + ([(b, 0, 6)] if b else [])
            index += [(b, 1, 0), (b, 1, 4), (b, 1, 5)] + ([(b, 1, 6)] if b else [])
            index += [(b, 2, 0), (b, 2, 5)] + ([(b, 2, 6)] if b else [])
        index += [(3, 0, 0), (3, 1, 0), (3, 2, 0)]
        self._W = W.reshape(4, 21)
        self._W_flat = self._W.reshape(-1)  # a view: writes go to _W
        self._W_index = np.ravel_multi_index(np.array(index).T, (4, 3, 7))
        # D = P_h W is linear in the 33 written entries v: (P_h W).ravel() = M [v; 1], M's column i = (P_h E_i).ravel()
        # (E_i the unit W of entry i; the last column the constant entries). M follows P_h (see _set_reference).
        E = np.zeros((34, 84))
        E[np.arange(33), self._W_index] = 1.0
        E[33] = self._W_flat
        self._W_basis = E.reshape(34, 4, 21)
        self._M = np.einsum("jb,ibk->jki", self._P_h_chart, self._W_basis).reshape(-1, 34)
        # Buffers of the usual frame (every point): the products write into them, so their views are made once here
        D2 = np.zeros((n_obj, 21))  # P_h W of a full frame
        D3 = D2.reshape(n_obj, 3, 7)
        Cn3 = np.zeros((n_obj, 2, 7))  # [nu | C] of a full frame, by point and pixel coordinate
        Cn = Cn3.reshape(2 * n_obj, 7)
        self._full = _FullFrame(D2.reshape(-1), D3, D3[:, 2, 0], D3[:, 2:, :1], D3[:, :2, :1], D3[:, :2, 0],
                                D3[:, 2:, :], D3[:, :2, :], Cn3, Cn3[:, :, 0], Cn, Cn.T, Cn[:, 0])  # fmt: skip
        flat = np.zeros(13 * 12 + 49)  # KK_t (13, 12) then G (7, 7): K nu (KK_t's last row) and G[0] adjacent
        KK_t = flat[:156].reshape(13, 12)
        G = flat[156:].reshape(7, 7)  # Cn^T Cn of _correction
        R_t = np.zeros((13, 6))
        A_t = np.zeros((6, 6))
        self._corr = _CorrectionBuffers(G, G[0], G[1:].T, R_t, R_t[:6], R_t.T, A_t, A_t.T, KK_t, KK_t[:12], KK_t[12],
                                        flat[144:163])  # fmt: skip
        self._AP = np.zeros((12, 12))  # buffers of _predict
        self._P_pred = np.zeros((12, 12))
        self._P_pred6 = self._P_pred[:6]
        self._P_pred6_T = self._P_pred6.T
        self._rhs_P = self._rhs_t[:12, 1:]
        self._gates: dict[int, float] = {}
        self._transition: tuple[float, FloatArray, FloatArray, FloatArray] | None = None  # (dt, A, A^T, Q)
        self._x = np.zeros(12)
        self._P = np.eye(12)
        self._stamp = math.nan
        self._initialised = False
        self.innovation: FloatArray = np.zeros(0)
        self.nis: float = math.nan
        self.rejected = False
        self.n_points = 0
        self.point_mask: NDArray[np.bool_] = np.zeros(n_obj, dtype=bool)  # points used by the last update
        self.gated_points = 0  # usable points the per-point gate left out of the last update
        self.n_updates = 0
        self.consecutive_rejections = 0
        self.recentres = 0

    @classmethod
    def with_paper_tuning(
        cls, camera: PinholeCamera, object_points: ArrayLike = CUBE_POINTS, r: float = PAPER_R, q: float = PAPER_Q,
        **options: object,
    ) -> PoseEKF:  # fmt: skip
        """The paper's ``r = 1000, q = 0.01`` read as ``R = r I`` px^2 and a discrete ``Q = q I`` per step."""
        return cls(camera, object_points, pixel_sigma=math.sqrt(r), discrete_process_noise=q, **options)  # type: ignore[arg-type]

    @staticmethod
    def _sigmas(value: ArrayLike, name: str) -> FloatArray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (6,) or not np.isfinite(arr).all() or (arr <= 0).any():
            raise EstimationError(
                f"PoseEKF {name}: expected 6 finite standard deviations > 0, got {np.asarray(value).tolist()}"
            )
        return arr

    # -- state ----------------------------------------------------------------------------------

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def stamp(self) -> float:
        """Stamp (s) of the last reset or update; NaN when uninitialised."""
        return self._stamp

    def _global_angles(self) -> tuple[float, float, float]:
        return euler_zyx(rotation_zyx(*self._x[3:6].tolist()) @ self._R_ref)

    def _global(self) -> tuple[FloatArray, FloatArray]:
        """State (internal order) over the global ZYX angles of ``T_camera_object`` and the chart-to-global Jacobian."""
        x = self._x
        theta_g = np.array(self._global_angles())
        rate_g, D, L = chart_change_jacobian(x[3:6], x[9:12], theta_g)
        xg = x.copy()
        xg[3:6] = (theta_g + math.pi) % (2.0 * math.pi) - math.pi
        xg[9:12] = rate_g
        return xg, _chart_jacobian(D, L)

    @property
    def state(self) -> FloatArray:
        """The 12-vector of eq. (15) over the global ZYX angles of ``T_camera_object`` (in [-pi, pi)) and rates."""
        return self._global()[0][EQ15_FROM_INTERNAL]

    @property
    def covariance(self) -> FloatArray:
        """Covariance (12,12) of :attr:`state` (eq. (15) order): ``J P_c J^T`` with J the chart-to-global Jacobian."""
        _, J = self._global()
        C = J @ self._P @ J.T
        return (0.5 * (C + C.T))[np.ix_(EQ15_FROM_INTERNAL, EQ15_FROM_INTERNAL)]

    @property
    def pose_covariance(self) -> FloatArray:
        """Covariance (6,6) of ``[x, y, z, phi, alpha, psi]`` (m, rad; ZYX Euler angles of ``T_camera_object``)."""
        return self.pose_covariances()[0]

    @property
    def pose_covariance_fixed_axes(self) -> FloatArray:
        """Covariance (6,6) of ``[x, y, z, w_x, w_y, w_z]``: small rotations about the fixed camera axes.

        The ``geometry_msgs/PoseWithCovariance`` convention (``R -> exp([w]x) R``); ``w = E(theta_c)
        dtheta_c`` from the chart, defined at every attitude (also at gimbal lock).
        """
        return self.pose_covariances()[1]

    def pose_covariances(self, T_camera_object: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """``(pose_covariance, pose_covariance_fixed_axes)`` in one go (pass the current estimate if known).

        Only the rotation block changes: ``M P_rr M^T`` and ``P_tr M^T`` with ``M = E(theta_c)`` (fixed axes)
        and then ``E(theta_g)^-1`` (global ZYX angles, ``theta_g`` those of ``T_camera_object``).
        """
        M = euler_rate_matrix(float(self._x[3]), float(self._x[4]))
        if T_camera_object is None:
            phi, alpha, _ = self._global_angles()
        else:
            phi, alpha, _ = euler_zyx(T_camera_object[:3, :3])
        A = self._cov_map  # diag(I, M), then diag(I, E(theta_g)^-1): the translation rows pass unchanged
        A[3:, 3:] = M
        f = A @ self._P[:6, :6] @ A.T
        fixed = 0.5 * (f + f.T)
        A[3:, 3:] = euler_rate_matrix_inverse(phi, alpha)
        e = A @ fixed @ A.T
        euler = 0.5 * (e + e.T)
        return euler, fixed

    @property
    def chart_state(self) -> FloatArray:
        """The 12-vector of eq. (15) over the chart's angles ``theta_c`` (``R_camera_object = R(theta_c) R_ref``)."""
        return self._x[EQ15_FROM_INTERNAL].copy()

    @property
    def chart_covariance(self) -> FloatArray:
        """Covariance (12,12) of :attr:`chart_state`, the filter's own (eq. (15) order)."""
        return self._P[np.ix_(EQ15_FROM_INTERNAL, EQ15_FROM_INTERNAL)].copy()

    @property
    def R_ref(self) -> FloatArray:
        """The chart's reference rotation (3,3): ``R_camera_object = R(theta_c) R_ref``."""
        return self._R_ref.copy()

    @property
    def T_camera_object(self) -> FloatArray:
        """The current estimate (4,4)."""
        self._require_initialised()
        return self._pose_T(self._x)

    def _pose_T(self, x: FloatArray) -> FloatArray:
        """``T_camera_object`` (4,4) of a chart state: rotation ``R(theta_c) R_ref``."""
        T = self._transform(x)
        T[:3, :3] = T[:3, :3] @ self._R_ref
        return T

    def _set_reference(self, R_ref: FloatArray) -> None:
        self._R_ref = R_ref
        self._R_ref_rows = R_ref.tolist()
        self._P_h_chart[:, :3] = self.object_points @ R_ref.T
        self._M[...] = np.einsum("jb,ibk->jki", self._P_h_chart, self._W_basis).reshape(-1, 34)

    def _recentre(self) -> None:
        """Move the chart onto the estimate: ``R_ref <- R(theta_c) R_ref``, ``theta_c <- 0``, rates and P mapped."""
        x = self._x
        rate_b, D, L = chart_change_jacobian(x[3:6], x[9:12], (0.0, 0.0, 0.0))
        self._set_reference(rotation_zyx(*x[3:6].tolist()) @ self._R_ref)
        x = x.copy()
        x[3:6] = 0.0
        x[9:12] = rate_b
        J = _chart_jacobian(D, L)
        P = J @ self._P @ J.T
        self._x, self._P = x, 0.5 * (P + P.T)
        self.recentres += 1

    @staticmethod
    def _transform(x: FloatArray) -> FloatArray:
        """``T_camera_object`` (4,4) of the pose part of a state (internal order), ``R`` of eq. (1)."""
        tx, ty, tz, phi, alpha, psi = x[:6].tolist()
        return make_T(rotation_zyx(phi, alpha, psi), np.array([tx, ty, tz]), check=False)

    def _require_initialised(self) -> None:
        if not self._initialised:
            raise EstimationError(
                "PoseEKF: expected an initialised filter (call reset(T_camera_object, stamp)), got none"
            )

    def reset(
        self,
        T_camera_object: ArrayLike | None = None,
        stamp: float | None = None,
        pose_covariance: ArrayLike | None = None,
        *,
        covariance_rotation: str = "euler_zyx",
    ) -> None:
        """Start at ``T_camera_object`` with zero rates at ``stamp`` (s); ``None`` makes it uninitialised.

        The chart is centred on the pose (``R_ref = R_camera_object``, ``theta_c = 0``). ``pose_covariance``
        (6,6) replaces the default diagonal ``initial_pose_sigma^2`` (over the translation and the chart's
        angles); it is over ``[x, y, z, phi, alpha, psi]`` (global ZYX angles, ``covariance_rotation=
        "euler_zyx"``; ill-posed at gimbal lock) or over ``[x, y, z, w_x, w_y, w_z]`` (rotations about the
        fixed camera axes, ``"fixed_axes"``, as :attr:`pose_covariance_fixed_axes`). The rates start with
        ``initial_rate_sigma^2``.
        """
        if T_camera_object is None:
            self._initialised = False
            self._stamp = math.nan
            self.innovation, self.nis, self.rejected, self.n_points = np.zeros(0), math.nan, False, 0
            self.consecutive_rejections = 0
            self.point_mask, self.gated_points = np.zeros(len(self.object_points), dtype=bool), 0
            return
        T = np.asarray(T_camera_object, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise EstimationError(f"PoseEKF.reset: expected a finite (4, 4) T_camera_object, got shape {T.shape}")
        if stamp is None or not math.isfinite(stamp):
            raise TimestampError(f"PoseEKF.reset: expected a finite stamp (s) with the pose, got {stamp}")
        U, _, Vt = np.linalg.svd(T[:3, :3])
        if abs(np.linalg.det(U @ Vt) - 1.0) > 1e-6 or np.abs(T[:3, :3] - U @ Vt).max() > 1e-6:
            raise EstimationError("PoseEKF.reset: expected a rotation block in SO(3) in T_camera_object")
        if covariance_rotation not in ("euler_zyx", "fixed_axes"):
            raise EstimationError(
                f"PoseEKF.reset covariance_rotation: expected 'euler_zyx' or 'fixed_axes', got {covariance_rotation!r}"
            )
        R_ref = U @ Vt
        x = np.zeros(12)
        x[:3] = T[:3, 3]
        P0 = np.zeros((12, 12))
        if pose_covariance is None:
            P0[:6, :6] = np.diag(self.initial_pose_sigma**2)
        else:
            C = np.asarray(pose_covariance, dtype=np.float64)
            if C.shape != (6, 6) or not np.isfinite(C).all():
                raise EstimationError(f"PoseEKF.reset: expected a finite (6, 6) pose covariance, got {C.shape}")
            J = np.eye(6)
            if covariance_rotation == "euler_zyx":  # global angles -> chart at 0: D = E(0)^-1 E(theta_g)
                phi, alpha, _ = euler_zyx(R_ref)
                J[3:, 3:] = euler_rate_matrix_inverse(0.0, 0.0) @ euler_rate_matrix(phi, alpha)
            else:  # w = E(0) dtheta_c
                J[3:, 3:] = euler_rate_matrix_inverse(0.0, 0.0)
            C = J @ C @ J.T
            P0[:6, :6] = 0.5 * (C + C.T)
        P0[6:, 6:] = np.diag(self.initial_rate_sigma**2)
        self._set_reference(R_ref)
        self._x, self._P = x, P0
        self._stamp = float(stamp)
        self._initialised = True
        self.innovation, self.nis, self.rejected, self.n_points, self.n_updates = np.zeros(0), math.nan, False, 0, 0
        self.consecutive_rejections = 0

    # -- filter ---------------------------------------------------------------------------------

    def _predict(self, dt: float) -> tuple[FloatArray, FloatArray]:
        """Eqs. (18)-(19) with the white-acceleration Q: predicted state and covariance (internal order).

        ``A = [[I, dt I], [0, I]]`` on ``[pose; rates]``; ``Q`` per coordinate ``q [[dt^3/3, dt^2/2],
        [dt^2/2, dt]]`` (or the discrete ``q I``). ``A P A^T`` is made exactly symmetric again by
        :meth:`update` (a rejected update keeps the prediction: symmetrised there).
        """
        cached = self._transition
        # the usual case: frames at a fixed rate, whose stamps k / rate give the same dt to within a few ulp
        if cached is not None and abs(cached[0] - dt) <= 1e-12 * dt:
            dt, A, At, Q = cached
        else:
            A = self._eye12.copy()
            A.reshape(-1)[6:72:13] = dt  # the (pose, rate) diagonal of the upper-right block
            At = A.T.copy()
            if self._q_discrete is None:
                Q = (self._q_basis @ (dt**3 / 3.0, dt * dt / 2.0, dt)).reshape(12, 12)
            else:
                Q = self._q_discrete
            self._transition = (dt, A, At, Q)
        # np.dot: for these small operands BLAS through np.dot costs less per call than the matmul ufunc
        # P_pred in a buffer (read by this update only: every stored covariance is a new array), its views made once
        P_pred = np.dot(np.dot(A, self._P, out=self._AP), At, out=self._P_pred)
        P_pred += Q
        # A x on floats: the pose plus dt times its rate, the rates unchanged
        x0, x1, x2, x3, x4, x5, v0, v1, v2, v3, v4, v5 = self._x.tolist()
        x_pred = np.fromiter(
            (x0 + dt * v0, x1 + dt * v1, x2 + dt * v2, x3 + dt * v3, x4 + dt * v4, x5 + dt * v5,
             v0, v1, v2, v3, v4, v5),
            FLOAT64, 12,
        )  # fmt: skip
        return x_pred, P_pred

    def _project(self, pose: FloatArray, P_h: FloatArray) -> FloatArray:
        """``D`` (m, 3, 7): the pixels ``(u, v)`` of the points ``P_h = [P_o 1]`` (m,4) and their derivatives, over Z.

        ``G(w)`` (eq. (17)) is ``D[:, :2, 0]`` and ``dG/dpose`` (eq. (20)) is ``D[:, :2, 1:] - D[:, :2, :1] D[:, 2:,
        1:]`` (:meth:`_measure`). One product ``P_h W`` gives, per point, ``p = K (R P_o + t)`` (K the camera
        matrix) and its derivatives: ``dP_c/dt = I`` and ``dP_c/d(phi, alpha, psi) = (dR/dphi, dR/dalpha, dR/dpsi)
        P_o`` of the closed-form ``R`` of eq. (1), times K. Then ``(u, v) = (p_0, p_1) / Z`` and ``d(u, v) = (dp_01
        - (u, v) dZ) / Z`` (``= fx/Z (dX - (X/Z) dZ), fy/Z (dY - (Y/Z) dZ)``; Z = p_2 as K's last row is (0, 0,
        1)). ``W`` is a buffer of the filter: only its 33 pose-dependent entries are written per call.
        """
        self._W_flat[self._W_index] = self._W_values(pose)[:33]
        D = np.dot(P_h, self._W).reshape(-1, 3, 7)  # D[j, c, 0] = (K P_c)[j, c]; D[j, c, 1:] = its derivatives
        Z = D[:, 2, 0]
        self._check_depths(Z)
        D /= Z[:, None, None]  # now D[j, :2, 0] = (u, v), D[j, 2, 0] = 1 and the derivatives over Z
        return D

    def _check_depths(self, Z: FloatArray) -> None:
        if min(Z.tolist()) <= self.camera.min_depth:
            raise BehindCameraError(
                f"PoseEKF: expected the predicted pose to put every measured point in front of the camera, got depths "
                f"{np.round(Z, 4).tolist()} m (filter lost; reset it)"
            )

    def _W_values(self, pose: FloatArray) -> tuple[float, ...]:
        """The 33 pose-dependent entries of the buffer ``W`` of :meth:`_project`, in ``_W_index`` order, and 1.0 (the
        coefficient of the constant entries in ``M``); pose: (6,) or the whole state."""
        tx, ty, tz, phi, alpha, psi = pose.tolist()[:6]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation_zyx_rows(phi, alpha, psi)  # R of eq. (1)
        cf, sf = math.cos(phi), math.sin(phi)
        ca, sa = math.cos(alpha), math.sin(alpha)
        cp, sp = math.cos(psi), math.sin(psi)
        fx, fy, cx, cy = self._intrinsics
        # dR/dalpha term by term; dR/dphi = [z]x R (rows -R1, R0, 0); dR/dpsi = R [x]x (columns 0, R2, -R1)
        a00, a01, a02 = -cf * sa, cf * ca * sp, cf * ca * cp
        a10, a11, a12 = -sf * sa, sf * ca * sp, sf * ca * cp
        a20, a21, a22 = -ca, -sa * sp, -sa * cp
        # W[b, c, k] (b: the point's coordinate x, y, z, 1; c: the row of K [R t]; k = 0 the point, 1..3 d/dt,
        # 4..6 d/d(phi, alpha, psi)); rows c = 0, 1 of K are (fx, 0, cx), (0, fy, cy)
        return (
            fx * r00 + cx * r20, fx * -r10, fx * a00 + cx * a20,  # b = x
            fy * r10 + cy * r20, fy * r00, fy * a10 + cy * a20,
            r20, a20,
            fx * r01 + cx * r21, fx * -r11, fx * a01 + cx * a21, fx * r02 + cx * r22,  # b = y
            fy * r11 + cy * r21, fy * r01, fy * a11 + cy * a21, fy * r12 + cy * r22,
            r21, a21, r22,
            fx * r02 + cx * r22, fx * -r12, fx * a02 + cx * a22, fx * -r01 - cx * r21,  # b = z
            fy * r12 + cy * r22, fy * r02, fy * a12 + cy * a22, fy * -r11 - cy * r21,
            r22, a22, -r21,
            fx * tx + cx * tz, fy * ty + cy * tz, tz,  # b = 1
            1.0,
        )

    def _measure(self, pose: FloatArray, P_h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``G(w)`` (2m,) px and ``dG/dpose`` (2m,6) for the points ``P_h = [P_o 1]`` (m,4): eqs. (17), (20)."""
        D = self._project(pose, P_h)
        g = D[:, :2, :1]
        H = D[:, :2, 1:] - g * D[:, 2:, 1:]
        return g.reshape(-1), H.reshape(-1, 6)

    def _innovation_and_jacobian(self, pose: FloatArray, P_h: FloatArray, uv: FloatArray) -> FloatArray:
        """``[nu | C]`` (2m, 7): the innovation ``z - G(w)`` (px) and ``C = dG/dpose`` of :meth:`_measure`.

        ``C`` is :meth:`_measure`'s (the same operations, bit for bit, for a subset of the points; for every point
        the same after ``D = P_h W``, computed as the product ``M [v; 1]`` of the same linear map, equal to rounding,
        into buffers); both in one array so that one product ``[nu | C]^T [nu | C]`` gives ``nu.nu``, ``C^T nu`` and
        ``C^T C`` (:meth:`_correction`).
        """
        if P_h is not self._P_h_chart:  # a subset of the points: new arrays
            D = self._project(pose, P_h)
            g = D[:, :2, :1]
            out = D[:, :2, :] - g * D[:, 2:, :]  # column 0 (~0) is overwritten by nu below
            np.subtract(uv.reshape(-1, 2, 1), g, out=out[:, :, :1])
            return out.reshape(-1, 7)
        b = self._full  # every point: the same operations into the buffers (views made once)
        np.dot(self._M, np.fromiter(self._W_values(pose), FLOAT64, 34), out=b.D_flat)  # = (P_h W).ravel()
        self._check_depths(b.Z)
        np.divide(b.D3, b.Zb, out=b.D3)
        np.multiply(b.g, b.Dz, out=b.Cn3)
        np.subtract(b.Dxy, b.Cn3, out=b.Cn3)
        np.subtract(uv, b.g2, out=b.nu2)  # (n, 2) views: the same subtraction
        return b.Cn

    def measurement_jacobian(self, pose: ArrayLike, visible: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
        """``G(w)`` (2m,) px and ``C = dG/dpose`` (2m,6) over ``[x, y, z, phi, alpha, psi]`` (eqs. (17), (20)).

        The angles are global (a chart with ``R_ref = I``); the filter itself measures in its chart, the same
        function of the rotated points ``R_ref P_o``. The rate columns of eq. (20) are zero and left out.
        Raises :class:`BehindCameraError` if a
        measured point is behind the camera at this pose.
        """
        p = np.asarray(pose, dtype=np.float64)
        P_h = self._P_h if visible is None else self._P_h[np.asarray(visible, dtype=bool)]
        return self._measure(p[:6], P_h)

    def _gate(self, dof: int) -> float:
        if self.gate_probability is None:
            return math.inf
        gate = self._gates.get(dof)
        if gate is None:
            gate = float(2.0 * gammaincinv(0.5 * dof, self.gate_probability))  # = scipy.stats.chi2.ppf
            self._gates[dof] = gate
        return gate

    def update(self, image_points: ArrayLike, stamp: float) -> FloatArray:
        """Predict to ``stamp`` and correct with the visible image points (N,2) px; return ``T_camera_object``.

        Raises (leaving the filter unchanged): :class:`TimestampError` for a non-finite stamp or
        ``dt = stamp - last stamp <= 0``, :class:`NotEnoughPointsError` below ``min_points`` visible points,
        :class:`BehindCameraError` when the prediction puts a point behind the camera, and
        :class:`EstimationError` for malformed image points or an uninitialised filter.
        """
        if not self._initialised:
            self._require_initialised()
        if stamp is None or not math.isfinite(stamp):
            raise TimestampError(f"PoseEKF.update: expected a finite stamp (s), got {stamp}")
        stamp = float(stamp)
        dt = stamp - self._stamp
        if not dt > 0:
            raise TimestampError(
                f"PoseEKF.update: expected a stamp after the last one ({self._stamp:.9f} s), "
                f"got {stamp:.9f} s (dt = {dt:.3g} s)"
            )
        x, P = self._predict(dt)
        P_h = self._P_h_chart
        Cn: FloatArray | None = None
        if (  # a float64 (N, 2) frame: tried as the usual frame, every point seen (the mask the constant all-true one)
            type(image_points) is np.ndarray and image_points.shape == self._all_points_shape
            and image_points.dtype is FLOAT64 and math.isfinite(np.vdot(image_points, image_points))
        ):  # fmt: skip  (a NaN or infinite pixel makes the sum of squares non-finite with no NumPy warning: 1 us)
            try:
                Cn = self._innovation_and_jacobian(x, P_h, image_points)
                nis = self._correction(Cn, P)
            except BehindCameraError:  # the checked path below raises, in its order (points first)
                Cn = None
            # an overflow makes the NIS non-finite: the checked path below then tells hidden points (NaN rows) from
            # malformed input, as for the non-finite pixels it gets directly
            if Cn is not None and math.isfinite(nis):
                uv, mask, m, full = image_points, self._all_points, len(self._all_points), True
            else:
                Cn = None
        if Cn is None:
            uv, mask = usable_mask(image_points, len(self.object_points))
            m = int(np.count_nonzero(mask))
            if m < self.min_points:
                raise NotEnoughPointsError(self.min_points, m, "ekf")
            full = m == len(mask)
            Cn = self._innovation_and_jacobian(x, P_h if full else P_h[mask], uv if full else uv[mask])
            nis = self._correction(Cn, P)
        used = mask
        gated = 0
        # Per-point gate. A point's d_j = nu_j^T S_jj^-1 nu_j never exceeds the frame's NIS (a marginal
        # Mahalanobis distance is at most the joint one), so only a frame with NIS above the point gate can
        # hold an outlier: the usual frame pays one comparison.
        if nis > self._point_gate:
            C = Cn[:, 1:]
            CP = C @ P[:6, :6]  # the (2,2) blocks [[a, b], [b, c]] of S = C P C^T + R, row by row
            var = self._pixel_var
            a = np.einsum("ij,ij->i", CP[0::2], C[0::2]) + var
            c = np.einsum("ij,ij->i", CP[1::2], C[1::2]) + var
            b = np.einsum("ij,ij->i", CP[0::2], C[1::2])
            nu_u, nu_v = Cn[0::2, 0], Cn[1::2, 0]
            keep = (c * nu_u * nu_u - 2.0 * b * nu_u * nu_v + a * nu_v * nu_v) <= self._point_gate * (a * c - b * b)
            if not keep.all():
                gated = m - int(np.count_nonzero(keep))
                used = mask.copy()
                used[np.flatnonzero(mask)[~keep]] = False
                m -= gated
                self._stamp = stamp
                self.point_mask, self.gated_points = used, gated
                if m < self.min_points:  # too few points agree with the prediction: reject the frame
                    self.innovation, self.nis, self.n_points = Cn[:, 0].copy(), math.inf, m
                    return self._reject(x, P)
                Cn = Cn[np.repeat(keep, 2)]
                nis = self._correction(Cn, P)
        self.innovation, self.nis, self.n_points = (self._full.nu if Cn is self._full.Cn else Cn[:, 0]).copy(), nis, m
        self.point_mask, self.gated_points = used, gated
        self._stamp = stamp
        if nis > (self._gates.get(2 * m) or self._gate(2 * m)):
            return self._reject(x, P)
        # eq. (22): x += K nu (x is the prediction's own array); eq. (23) as P - K C P, which for this (optimal)
        # gain equals the Joseph form (I - KC) P (I - KC)^T + K R K^T (K S K^T = K C P); symmetrised (Pn + Pn^T)/2
        x += self._corr.K_nu
        Pn = P - self._corr.KCP_t  # (K C P)^T: the same after the symmetrisation
        Pn = Pn + Pn.T  # a new array: no overlap of the operands to buffer (Pn += Pn.T would copy Pn.T first)
        Pn *= 0.5
        self._x, self._P = x, Pn
        self.rejected = False
        self.consecutive_rejections = 0
        self.n_updates += 1
        return self._finish()

    def _correction(self, Cn: FloatArray, P: FloatArray) -> float:
        """The NIS ``nu^T S^-1 nu`` from ``Cn = [nu | C]`` (2m, 7), and ``[K C P | K nu]^T`` (13, 12) in the buffer
        ``self._corr.KK_t`` (views ``KCP_t``, ``K_nu``): eqs. (21)-(23).

        The measurement sees only the 6 pose states (``H = [C 0]``) and ``R = s^2 I`` (s = pixel_sigma), so the
        (2m, 2m) ``S = C P_pp C^T + s^2 I`` need not be formed: by the push-through identity ``C^T (C P_pp C^T +
        s^2 I)^-1 = (C^T C P_pp + s^2 I)^-1 C^T``, the gain is ``K = P[:, :6] A^-1 C^T`` with the (6, 6) ``A =
        C^T C P_pp + s^2 I`` (eigenvalues those of the SPD ``P_pp^1/2 C^T C P_pp^1/2 + s^2 I``, all >= s^2), and
        ``[K C P | K nu] = P[:, :6] A^-1 [C^T C P[:6, :] | C^T nu]``: one (7, 7) product ``Cn^T Cn``, one LU solve
        (LAPACK ``gesv``) with 13 right-hand sides, one (12, 6) product. With ``I - C K = s^2 S^-1`` (from ``S -
        C P_pp C^T = s^2 I``), ``nu^T S^-1 nu = nu^T (nu - C (K nu)_pose) / s^2 = (nu.nu - (C^T nu).(K nu)_pose) /
        s^2``. Tested against the textbook filter (explicit S^-1 and the Joseph form) in ``test_fast_paths.py``.
        """
        c = self._corr  # buffers: the products write into them (their views made once)
        np.dot(self._full.Cn_T if Cn is self._full.Cn else Cn.T, Cn, out=c.G)  # [[nu.nu, nu^T C], [C^T nu, C^T C]]
        # The system in Fortran order (what LAPACK takes without a copy): the C-ordered transposes A^T, R^T
        rhs_t = self._rhs_t  # [[0, P[:6, :]^T], [1, 0]] (13, 7): the constant entries set in __init__
        if P is self._P_pred:
            P6 = self._P_pred6
            self._rhs_P[...] = self._P_pred6_T
        else:
            P6 = P[:6]
            rhs_t[:12, 1:] = P6.T
        np.dot(rhs_t, c.G1_T, out=c.R_t)  # [C^T C P[:6, :] | C^T nu]^T (13, 6)
        np.add(c.R_t6, self._pixel_var_eye6, out=c.A_t)
        _, _, Y, info = dgesv(c.A_t_T, c.R_t_T, 1, 1)  # overwrite_a, overwrite_b (positional: f2py's keywords cost)
        if info != 0:
            raise EstimationError("PoseEKF.update: singular (C^T C P_pp + R) in the gain (covariance not PSD)")
        # [K C P | K nu]^T = Y^T P[:6, :] with the rows of P (P[:, :6] = P[:6, :]^T to rounding: P is symmetric)
        np.dot(Y.T, P6, out=c.KK_t)
        # K nu, then nu.nu and nu^T C (G's first row; G is symmetric: Cn^T Cn by syrk), in one read
        d0, d1, d2, d3, d4, d5, _, _, _, _, _, _, nn, g0, g1, g2, g3, g4, g5 = c.K_nu_G0.tolist()
        nis = (nn - (g0 * d0 + g1 * d1 + g2 * d2 + g3 * d3 + g4 * d4 + g5 * d5)) / self._pixel_var
        return nis

    def _reject(self, x: FloatArray, P: FloatArray) -> FloatArray:
        """Keep the prediction (``x``, ``P``) as the state: the frame was rejected."""
        self.rejected = True
        self.consecutive_rejections += 1
        self._x, self._P = x, 0.5 * (P + P.T)
        return self._finish()

    def _finish(self) -> FloatArray:
        """Wrap the angles into [-pi, pi), re-centre the chart if needed, and return ``T_camera_object``."""
        x = self._x
        tx, ty, tz, a, b, c = x.tolist()[:6]
        if not (-math.pi <= a < math.pi and -math.pi <= b < math.pi and -math.pi <= c < math.pi):
            x[3:6] = (x[3:6] + math.pi) % (2.0 * math.pi) - math.pi  # only when outside (rounding otherwise)
            a, b, c = x[3:6].tolist()
        if max(abs(a), abs(b), abs(c)) > self.recentre_threshold:
            self._recentre()
            a = b = c = 0.0
        # R(theta_c) R_ref on floats: the rows of R(theta_c) (eq. (1)) times the columns of R_ref
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._R_ref_rows
        (q00, q01, q02), (q10, q11, q12), (q20, q21, q22) = rotation_zyx_rows(a, b, c)
        return np.fromiter((
            q00 * p00 + q01 * p10 + q02 * p20, q00 * p01 + q01 * p11 + q02 * p21, q00 * p02 + q01 * p12 + q02 * p22, tx,
            q10 * p00 + q11 * p10 + q12 * p20, q10 * p01 + q11 * p11 + q12 * p21, q10 * p02 + q11 * p12 + q12 * p22, ty,
            q20 * p00 + q21 * p10 + q22 * p20, q20 * p01 + q21 * p11 + q22 * p21, q20 * p02 + q21 * p12 + q22 * p22, tz,
            0.0, 0.0, 0.0, 1.0,
        ), FLOAT64, 16).reshape(4, 4)  # fmt: skip
