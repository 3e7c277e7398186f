"""One tag position measurement: the chain's parameters for a known body pose, and its covariance.

Pure functions, no I/O; :mod:`alight.eval.estimate` (``alight estimate``) applies them
to the frames of a scored dataset.

Chain parameters (:func:`frame_chain`)
    A detection's ``T_CF`` is carried through :mod:`alight.estimation.chain`,
    camera C -> gimbal G -> body-planar BP -> world W, with the quadrotor pose
    ``T_WB`` at the capture time and the camera mount (``scenario.camera_mount``).
    :func:`frame_chain` derives the chain's parameters from them so that the chain
    reproduces the renderer's camera exactly (tested to 1e-9 m on every frame):

    * yaw: the body's Z-Y-X yaw (BP = Rz(yaw));
    * gimbal angles: the camera link's rotation relative to BP, ``R_BPG``, is
      ``I`` for a stabilised mount and the body's roll/pitch for a body-fixed one;
      with the mount's forward tilt ``pitch_deg`` it is split as
      ``Rx(roll) Ry(pitch) Rz(rest)``; roll and pitch are the reported joint angles,
      ``Rz(rest)`` (zero for a gimbal mount, second order in the tilt for a body
      mount: a 2-axis gimbal cannot express it) goes into ``R_GC``;
    * pivot ``p_BPG = R_WBP^T R_WB p_BG``: the joint's position in BP *at that
      attitude*. The chain's fixed-pivot approximation (module doc of
      :mod:`~alight.estimation.chain`) is not needed because the attitude is known.

Measurement covariance (:class:`MeasurementNoiseConfig`, :func:`measurement_R`)
    ``model = "pnp"`` (default): the four-corner pose's first-order covariance
    (:func:`pnp_covariance_C`): the Jacobian ``J`` (8, 6) of the projected corners with
    respect to the pose, ``A = (J^T J)^-1``, and ``A J^T Sigma J A`` with ``Sigma`` the
    corners' noise, independent per corner (``sigma_px``) plus a shift common to all four
    (``sigma_common_px``). It follows range (lateral ~ rho, along the line of sight ~
    rho^2 / s), the tag's tilt and its place in the image, and it carries the coupling of
    tilt and lateral position (a small tilt shifts all four corners like a translation)
    that the closed form misses (~1.4x laterally at the image centre). It is the
    covariance of the least-squares pose, which the detectors report (IPPE refined by
    Levenberg-Marquardt, ``detector.backends.common.pose_T_CF``); tested against 3000
    noisy solves. ``f`` [px] is the focal length of the image the detector ran on (times
    the resize ``scale``), ``s`` [m] the tag's size; ``sigma_angle`` adds ``rho *
    angle`` laterally and a floor every axis, then it is rotated into W.

    ``model = "range"``: the older closed form, lateral std ``sigma_px rho / (2 f)``,
    along the line of sight ``(sqrt(2)/2) sigma_side_px rho^2 / (f s)``. ``model =
    "constant"`` uses ``ekf.meas_sigma_m`` per W axis (a constant 5 cm is 10-50x too loose
    at the 1-3 m of a landing and too tight at 15 m; the gate and the gain need R of the
    right size).

    The detector's SYSTEMATIC error (``bias_range_frac``, ``bias_lateral_px``,
    :func:`detector_bias_covariance`) is not in R: every sequence of the calibration reads
    the range ~0.1% long and the image position ~0.05 px off, the same way (a concave
    encoding of a blurred edge, the invariant's log or sRGB's gamma, moves its steepest
    point into the dark square); no number of frames averages that out, so like the
    navigation's slow errors it is a consider covariance added to P when the filter is
    scored (``alight estimate`` and the closed loop).

    What the measurement inherits from the quadrotor's own navigation error
    (:class:`OwnStateNoise`, from the navigation sensor's parameters,
    :mod:`alight.scenes.navigation`), term by term as the closed loop's chain reads it (a
    stabilised gimbal: the camera's attitude is BP's yaw, from the navigation estimate, and
    the gimbal's reported angles, from its encoders; the body's roll/pitch estimate does
    not enter, but for the pivot's millimetres):

    * white errors are measurement noise and go into R: the gimbal encoders' noise
      laterally to the line of sight (``rho * tilt``), the white yaw noise perpendicular to
      the horizontal camera-to-tag offset ``h`` (``|h| * yaw``) and the time-stamp jitter
      along the quadrotor's velocity (``|v| * jitter``);
    * the position JITTER (a smooth process correlated over ``pos_jitter_tau_s``, ~1 s,
      i.e. over tens of frames) is not: it moves the navigation frame, and with it every
      target measured from it, so the filter carries it as motion of its frame
      (:meth:`OwnStateNoise.frame_q`, ``EKFConfig.q_frame``). Taken as white noise in R
      (as before), it made R 3-5x too large at the landing's ranges (NIS 0.5-0.75 against
      3) while the filter averaged away a "noise" that does not average (the heading and
      speed states then read it as platform motion);
    * SLOW errors are neither: no number of measurements averages them out, and a filter
      that took them for white noise would read its own scatter as too small (NIS) while
      trusting a biased estimate (NEES). The position bias is common to the quadrotor and
      everything it measures (the target is estimated in the navigation frame and the
      relative position, which landing needs, is free of it); the yaw bias and the
      uncompensated time-stamp offset shift the measured target by ``|h| * yaw_bias`` and
      ``v * offset``: :func:`consider_covariance` gives that covariance (Schmidt's
      "consider" covariance: the errors the filter cannot observe), which the closed loop
      adds to P when it scores the filter's consistency (NEES). (A body-fixed camera would
      add the roll/pitch bias, ``rho * tilt_bias``; the closed loop flies a gimbal.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import configclass, param
from ..frames import R_to_rpy, rot_x, rot_y, rot_z
from ..scenes.quadrotor import R_GC, R_GC_DOWN, CameraMountConfig
from ..scenes.tags import square_corners_F
from .chain import GimbalAngles, GimbalMount, tag_position_W
from .ekf import EKFConfig

__all__ = ["MeasurementNoiseConfig", "OwnStateNoise", "FrameChain", "frame_chain", "measurement_R", "pnp_covariance_C",
           "consider_covariance", "detector_bias_covariance"]

_EDGE_FACTOR = math.sqrt(2.0) / 2.0   # std of the mean edge length per corner std (4 edges, 2 corners each)


@configclass
class MeasurementNoiseConfig:
    """Covariance of the tag position measurement (module doc, "Measurement covariance")."""

    model: str = param("pnp", choices=("pnp", "range", "constant"),
                       doc="'pnp' (default): the four-corner pose's first-order covariance through its "
                           "Jacobian (pnp_covariance_C: range-, angle- and image-position-dependent, with "
                           "the tilt/translation coupling); 'range': the older closed form (lateral ~ rho, "
                           "along the line of sight ~ rho^2; no coupling, ~1.4x too small laterally); "
                           "'constant': ekf.meas_sigma_m per W axis")
    sigma_px: float = param(0.125, gt=0.0, le=20.0,
                            doc="[px] 'pnp': the corners' INDEPENDENT noise per axis; 'range': the corner noise "
                                "that moves the tag's centre (lateral std sigma_px rho / 2f). At full "
                                "resolution. 'pnp' calibration (`alight calibrate`, eval/calibrate.py): maximum likelihood of (sigma_px, "
                                "sigma_common_px) over the position errors, less each sequence's mean (the "
                                "bias_* terms), of 150 detections at 2.4-3.9 m (shadow-sweep through the "
                                "default physical camera, invariant+window, poses refined by LM): 0.125 / "
                                "0.05 px, mean normalised error 2.89 (3 expected); gray on the same images: "
                                "0.35 / 0 px (set them when estimating from gray). 'range' calibration (IPPE "
                                "poses): 0.33 px (gray 0.48)")
    sigma_common_px: float = param(0.05, ge=0.0, le=20.0,
                                   doc="[px] 'pnp': a shift common to all four corners (per axis), on top of "
                                       "sigma_px, new every frame: what a detector's edge localisation does "
                                       "(shading, blur, a shadow edge). Calibrated with sigma_px (its doc)")
    bias_range_frac: float = param(0.0011, ge=0.0, le=0.5,
                                   doc="std of the detector's SYSTEMATIC range error, as a fraction of the range: "
                                       "not measurement noise (it does not average out), a consider covariance "
                                       "(module doc). Measured: every shadow-sweep sequence reads the range "
                                       "0.10-0.11% long through invariant+window (the dark square looks smaller: "
                                       "a concave encoding, the log or sRGB, moves a blurred edge's steepest point "
                                       "into the dark side; gray on the b/w print 0.36-0.46%)")
    bias_lateral_px: float = param(0.05, ge=0.0, le=20.0,
                                   doc="[px] std of the detector's systematic lateral (image-plane) offset per "
                                       "axis, a consider covariance like bias_range_frac. Measured: -0.03 to "
                                       "-0.06 px in u and v in every shadow-sweep sequence (invariant+window; "
                                       "gray 0.01-0.05)")
    sigma_side_px: float = param(0.15, gt=0.0, le=20.0,
                                 doc="[px] corner noise that changes the tag's apparent size, hence its range "
                                     "(std (sqrt(2)/2) sigma_side_px rho^2 / (f s)). Much less than the corner "
                                     "RMSE, which a common shift of all four corners dominates: same calibration, "
                                     "0.14 px for invariant+window (gray: 0.56 px)")
    sigma_angle_deg: float = param(0.0, ge=0.0, le=10.0,
                                   doc="[deg] angle error beyond the navigation's (OwnStateNoise), lateral std "
                                       "rho * angle, e.g. an uncalibrated camera mount; 0: calibrated (the "
                                       "attitude and gimbal errors come from the navigation preset)")
    sigma_floor_m: float = param(0.0, ge=0.0, le=10.0,
                                 doc="[m] std added on every axis, for what a model misses. 0 with 'pnp': the "
                                     "'range' closed form needed 1 mm (with the geometric camera's exact 0.3 px "
                                     "corner noise and perfect navigation it gave NIS 4.0-6.0 at 0 mm: it lacks "
                                     "the tilt/translation coupling, ~1.4x laterally); the Jacobian model gives "
                                     "NIS 2.3-3.1 there at 0 mm")


@dataclass(frozen=True)
class OwnStateNoise:
    """What a tag measurement inherits from the navigation error (stds; module doc).

    White parts (measurement noise): ``tilt_rad`` the camera's roll/pitch noise (the
    gimbal's encoders), ``yaw_rad`` yaw noise, ``time_s`` time-stamp jitter. Frame motion
    (process noise, :meth:`frame_q`): ``position_m`` (3,) [m] the position jitter per W
    axis, correlated over ``position_tau_s``. Slow parts (consider covariance):
    ``tilt_bias_rad`` (zero for the gimbal the closed loop flies), ``yaw_bias_rad``,
    ``time_offset_s`` (the uncompensated time-stamp offset, a constant)."""

    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_tau_s: float = 1.0
    tilt_rad: float = 0.0
    yaw_rad: float = 0.0
    time_s: float = 0.0
    tilt_bias_rad: float = 0.0
    yaw_bias_rad: float = 0.0
    time_offset_s: float = 0.0

    @staticmethod
    def from_nav(p) -> "OwnStateNoise":
        """From a :class:`alight.scenes.navigation.NavParams`, for a stabilised gimbal: the
        camera's roll/pitch error is the gimbal encoders' (the body's attitude errors do
        not reach it), its yaw error the navigation's."""
        rad = math.radians
        return OwnStateNoise(tuple(float(v) for v in p.pos_jitter_sigma_m), float(p.pos_jitter_tau_s),
                             rad(p.gimbal_sigma_deg), rad(p.att_white_sigma_deg[2]), p.camera_time_jitter_s, 0.0,
                             rad(p.att_bias_sigma_deg[2]), p.camera_time_offset_s)

    #: Fraction of the jitter's correlation time over which frame_q matches its motion.
    FRAME_MATCH = 0.25

    def frame_q(self) -> tuple[float, float]:
        """``EKFConfig.q_frame`` (horizontal, vertical) [m^2/s] for the position jitter.

        The jitter is a critically damped second-order Gauss-Markov process (std sigma,
        correlation time tau, ``scenes.navigation``): over an interval ``d`` it moves by a
        variance ``2 sigma^2 (1 - (1 + x) e^{-x})``, ``x = d / tau``; a random walk of
        intensity q moves by ``q d``. No q matches both at every interval (the jitter is
        smooth: ~d^2 at short ones, bounded at long ones), so q matches it over a quarter of
        tau (``FRAME_MATCH``; 0.21 sigma^2 / tau), about the filter's memory of its
        measurements. Chosen on the geometric default landing (gnss, seeds 0, 1, 3): matched
        over one 20 Hz frame (0.05 sigma^2 / tau) the filter stayed over-confident (7-state
        NEES 8-22, position 3.1-5.1), over tau (sigma^2 / tau) under-confident (NIS 1.9-2.1);
        at a quarter of tau the NEES, position NEES and NIS were in or at their bands."""
        x = self.FRAME_MATCH
        k = 2.0 * (1.0 - (1.0 + x) * math.exp(-x)) / (x * self.position_tau_s)
        sx, sy, sz = self.position_m
        return (0.5 * (sx * sx + sy * sy) * k, sz * sz * k)


def _about_ray(p: np.ndarray, var_along: float, var_across: float) -> np.ndarray:
    """Covariance (3, 3) symmetric about the line of sight to ``p`` (3,): ``var_along``
    along it, ``var_across`` in every direction across it."""
    u = p / math.sqrt(float(p @ p))
    return var_across * np.eye(3) + (var_along - var_across) * np.outer(u, u)


def _angle_cov(p_rel_W: np.ndarray, tilt: float, yaw: float) -> np.ndarray:
    """Covariance (3, 3) [m^2] of a point at ``p_rel_W`` (3,) [m] from the camera when the
    camera's attitude is off by ``tilt`` [rad] (about axes across the line of sight) and
    ``yaw`` [rad] (about the vertical)."""
    C = _about_ray(p_rel_W, 0.0, tilt * tilt * float(p_rel_W @ p_rel_W))
    e = np.array([-p_rel_W[1], p_rel_W[0], 0.0])       # e_z x h: where a yaw error moves the point
    return C + yaw * yaw * np.outer(e, e)


def consider_covariance(p_rel_W: np.ndarray, v_W: np.ndarray, own: OwnStateNoise) -> np.ndarray:
    """Covariance (3, 3) [m^2] of the SLOW navigation errors in a target measured at
    ``p_rel_W`` (3,) [m] from the camera, the quadrotor moving at ``v_W`` (3,) [m/s]:
    attitude biases and the uncompensated time-stamp offset (module doc)."""
    dv = np.asarray(v_W, dtype=float) * own.time_offset_s
    return _angle_cov(np.asarray(p_rel_W, dtype=float), own.tilt_bias_rad, own.yaw_bias_rad) + np.outer(dv, dv)


@dataclass(frozen=True, eq=False)
class FrameChain:
    """The chain's parameters for one frame (see :func:`frame_chain`).

    ``mount`` (R_GC, p_GC = 0, p_BPG), gimbal ``angles`` relative to BP, ``p_WB`` (3,)
    [m] body origin in W, ``yaw`` [rad] of BP in W, and ``R_WC`` (3, 3) the camera's
    rotation in W the chain implies (for rotating covariances)."""

    mount: GimbalMount
    angles: GimbalAngles
    p_WB: np.ndarray
    yaw: float
    R_WC: np.ndarray

    def position_W(self, T_CF: np.ndarray) -> np.ndarray:
        """Tag origin (3,) [m] in W from its pose T_CF (4, 4) in the camera (C -> G -> BP -> W)."""
        return tag_position_W(T_CF, self.mount, self.angles, self.p_WB, self.yaw)


def frame_chain(T_WB: np.ndarray, cam: CameraMountConfig) -> FrameChain:
    """Chain parameters reproducing the dataset's camera for body pose ``T_WB`` (4, 4) in W.

    ``cam``: the scenario's camera mount (``mount`` gimbal|body, ``p_BG`` [m],
    ``pitch_deg``). Module doc ("Chain parameters") gives the construction; it makes
    ``frame_chain(T_WB, cam).position_W(T_CF) == (T_WC @ T_CF)[:3, 3]`` with
    ``T_WC = scenes.quadrotor.T_WC_from_body(T_WB, cam)``, to rounding.
    """
    T_WB = np.asarray(T_WB, dtype=float)
    R_WB, p_WB = T_WB[:3, :3], T_WB[:3, 3].copy()
    yaw = R_to_rpy(R_WB)[2]
    R_WBP = rot_z(yaw)
    R_WG = R_WBP if cam.mount == "gimbal" else R_WB      # as scenes.quadrotor.T_WC_from_body
    R_BPG_true = R_WBP.T @ R_WG
    R_GC_mount = R_GC(cam)
    # The camera link's rotation if the camera sat straight down in it: split as
    # Rx(roll) Ry(pitch) Rz(rest); its third column is (sin p, -sin r cos p, cos r cos p).
    R_link = R_BPG_true @ R_GC_mount @ R_GC_DOWN.T
    roll = math.atan2(-R_link[1, 2], R_link[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, R_link[0, 2])))
    R_BPG = rot_x(roll) @ rot_y(pitch)
    R_GC_eff = R_BPG.T @ R_BPG_true @ R_GC_mount           # = Rz(rest) @ R_GC_DOWN
    p_BPG = R_WBP.T @ (R_WB @ np.asarray(cam.p_BG, dtype=float))
    mount = GimbalMount(R_GC=R_GC_eff, p_GC=np.zeros(3), p_BPG=p_BPG)
    R_WC = R_WBP @ R_BPG @ R_GC_eff
    R_WC.setflags(write=False)
    p_WB.setflags(write=False)
    return FrameChain(mount, GimbalAngles(roll, pitch), p_WB, yaw, R_WC)


def pnp_covariance_C(p_CF: np.ndarray, R_CF: np.ndarray, f_px: float, tag_size_m: float, sigma_px: float,
                     sigma_common_px: float) -> np.ndarray:
    """First-order covariance (3, 3) [m^2] in C of the tag's position from a four-corner pose.

    The pose (rotation ``R_CF`` (3, 3), position ``p_CF`` (3,) [m]) minimises the corners'
    reprojection error; to first order its error is ``A J^T e`` with ``J`` (8, 6) the
    Jacobian of the four projected corners (``f X / Z``, ``f Y / Z``) with respect to a
    rotation increment (left, ``R <- exp(d) R``) and the translation, ``A = (J^T J)^-1``, and
    ``e`` the corners' pixel error, whose covariance is ``sigma_px^2 I`` (independent)
    plus ``sigma_common_px^2`` on every pair of corners per axis (a common shift). Hence
    ``A J^T Sigma J A``, translation block. It depends on range, the tag's tilt and where
    it sits in the image, and carries the coupling of tilt and lateral position (a tilt
    shifts all corners a little, like a translation) that a closed form misses.
    """
    p = np.asarray(p_CF, dtype=float)
    R_CF = np.asarray(R_CF, dtype=float)
    P = square_corners_F(tag_size_m) @ R_CF.T                 # corners about the origin, in C
    X = P + p
    z = X[:, 2]
    if np.any(z <= 1e-6):
        raise ValueError(f"pnp_covariance_C: a tag corner is behind the camera (z = {z.min():.3g} m)")
    J = np.zeros((8, 6))
    for k in range(4):
        dpi = (f_px / z[k]) * np.array([[1.0, 0.0, -X[k, 0] / z[k]], [0.0, 1.0, -X[k, 1] / z[k]]])
        q = P[k]
        skew = np.array([[0.0, -q[2], q[1]], [q[2], 0.0, -q[0]], [-q[1], q[0], 0.0]])
        J[2 * k:2 * k + 2, :3] = -dpi @ skew                 # d X / d rotation = -[q]x
        J[2 * k:2 * k + 2, 3:] = dpi
    A = np.linalg.pinv(J.T @ J)
    JA = J @ A                                               # (8, 6)
    C = sigma_px ** 2 * (JA.T @ JA)
    if sigma_common_px > 0.0:
        g = JA.reshape(4, 2, 6).sum(axis=0)                  # a common shift per axis
        C = C + sigma_common_px ** 2 * (g.T @ g)
    Ct = C[3:, 3:]
    return 0.5 * (Ct + Ct.T)


def detector_bias_covariance(p_rel_W: np.ndarray, f_px: float, noise: MeasurementNoiseConfig) -> np.ndarray:
    """Covariance (3, 3) [m^2] of the detector's SYSTEMATIC error in a tag measured at
    ``p_rel_W`` (3,) [m] from the camera (any frame: it is isotropic about the line of
    sight): ``bias_range_frac * rho`` along the line of sight, ``bias_lateral_px * rho /
    f_px`` across it. A consider covariance: the filter cannot tell it from the tag's
    position, so it is added to P when the filter is scored (module doc), not to R."""
    p = np.asarray(p_rel_W, dtype=float)
    rho = float(np.linalg.norm(p))
    if rho == 0.0:
        return np.zeros((3, 3))
    return _about_ray(p, (noise.bias_range_frac * rho) ** 2, (noise.bias_lateral_px * rho / f_px) ** 2)


def _camera_R(p: np.ndarray, f_px: float, tag_size_m: float, noise: MeasurementNoiseConfig,
              R_CF: np.ndarray | None) -> np.ndarray:
    """The camera's part of the measurement covariance (3, 3) [m^2] in C (module doc)."""
    fl2 = noise.sigma_floor_m ** 2
    if noise.model == "pnp":
        R_CF = np.diag([1.0, -1.0, -1.0]) if R_CF is None else R_CF   # default: facing the camera
        return pnp_covariance_C(p, R_CF, f_px, tag_size_m, noise.sigma_px, noise.sigma_common_px) + fl2 * np.eye(3)
    rho = float(np.linalg.norm(p))
    var_lat = (noise.sigma_px * rho / (2.0 * f_px)) ** 2 + fl2
    var_rng = (_EDGE_FACTOR * noise.sigma_side_px * rho * rho / (f_px * tag_size_m)) ** 2 + fl2
    return _about_ray(p, var_rng, var_lat)


def measurement_R(p_CF: np.ndarray, R_WC: np.ndarray, f_px: float, tag_size_m: float,
                  noise: MeasurementNoiseConfig, ekf: EKFConfig, own: OwnStateNoise | None = None,
                  v_W: np.ndarray | None = None, R_CF: np.ndarray | None = None) -> np.ndarray:
    """Covariance (3, 3) [m^2] in W of a tag position measured at ``p_CF`` (3,) [m] in C.

    ``R_WC`` (3, 3): camera rotation in W; ``f_px``: focal length [px] of the image
    the detector ran on; ``tag_size_m``: the detected tag's size; ``own``: the
    navigation error the measurement inherits (None: none) with ``v_W`` (3,) [m/s] the
    quadrotor's velocity (for the time-stamp jitter); ``R_CF`` (3, 3): the tag's detected
    rotation ('pnp' model; None: facing the camera). Module doc for the model.
    """
    if noise.model == "constant":
        return ekf.R.copy()
    p = np.asarray(p_CF, dtype=float)
    R_C = _camera_R(p, f_px, tag_size_m, noise, R_CF)
    ang = math.radians(noise.sigma_angle_deg)
    if ang > 0.0:
        R_C = R_C + _angle_cov(p, ang, 0.0)
    R_W = R_WC @ R_C @ R_WC.T
    if own is not None:   # the position jitter is the frame's motion, not R (module doc)
        R_W = R_W + _angle_cov(R_WC @ p, own.tilt_rad, own.yaw_rad)
        if v_W is not None and own.time_s > 0.0:
            dv = np.asarray(v_W, dtype=float) * own.time_s
            R_W = R_W + np.outer(dv, dv)
    return 0.5 * (R_W + R_W.T)
