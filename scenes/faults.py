"""Faults of the closed loop as plain data: the ``[faults]`` config and its seeded event generators.

The closed loop (:mod:`alight.eval.loop`) flies the flight software on what its sensors
deliver; these are the ways a delivery goes wrong. Every fault is off by default
(``enabled = false``); its numbers are examples that say where they came from. Each
generator draws from its own :class:`numpy.random.Generator` (the loop spawns one child
of the run seed per fault), and draws the same number of values per frame whatever the
outcome, so enabling one fault never changes another's events (common random numbers
across a campaign's fault cases), and a run with every fault off draws nothing here.

==================  ==========================================================================
``drop``            frames lost: independently (``probability``) and in bursts by the Gilbert
                    two-state model: outside a burst a burst starts with
                    ``burst_start_probability`` per frame; inside one, each frame ends it with
                    probability ``1 / burst_mean_frames`` (geometric lengths of that mean).
                    A lost frame delivers no detections.
``latency``         capture-to-arrival time per frame: ``mean_s`` +- ``jitter_s`` (normal,
                    truncated at 0 by redrawing, or uniform of that std), replacing the loop's
                    fixed ``latency_s``; ``fifo`` keeps arrivals in capture order.
``spike``           with ``probability`` a frame's detection arrives ``extra_s`` later still.
``false_detection`` with ``probability`` per frame the detector reports a wrong tag: the
                    right id displaced by ``displacement_m`` (uniform in the range, uniform
                    horizontal direction in W), or (a ``wrong_id_fraction`` of them) the real
                    tag decoded as another id.
``gnss_outage``     no GNSS fixes for ``duration_s``: the navigation dead-reckons on its INS
                    (:class:`OutageDrift`), its error and reported sigma grow, then converge
                    back (critically damped, ``recover_tau_s``).
``gust``            discrete gusts, MIL-F-8785C's 1-cosine shape (:func:`one_minus_cosine`), on
                    top of the plant's Gauss-Markov gusts.
``freeze``          with ``probability`` the camera delivers its previous image again (the
                    same, stale detections) under the new time stamp.
==================  ==========================================================================

Event times (outages, gusts) are given (``start_s``) or drawn uniformly in ``window_s``
(``count`` of them). No Mitsuba, no detector types here: :mod:`alight.eval.faults`
applies the events to camera frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import configclass, param

__all__ = ["DropConfig", "LatencyConfig", "SpikeConfig", "FalseDetectionConfig", "GnssOutageConfig", "GustConfig",
           "FreezeConfig", "FaultConfig", "FAULT_NAMES", "FalseDetectionEvent", "FrameFault", "CameraFaults",
           "event_starts", "one_minus_cosine", "Gust", "DiscreteGusts", "OutageDrift", "truncated_normal"]

FAULT_NAMES = ("drop", "latency", "spike", "false_detection", "gnss_outage", "gust", "freeze")


def _window_ok(window: tuple[float, float]) -> None:
    if window[1] < window[0]:
        raise ValueError(f"window_s: {list(window)} must be [earliest, latest] with earliest <= latest")


@configclass
class DropConfig:
    """Camera frames lost (module doc)."""

    enabled: bool = param(False, doc="lose camera frames")
    probability: float = param(0.05, ge=0.0, le=1.0,
                               doc="probability that a frame is lost independently of the others (chosen: "
                                   "one in 20, a loaded USB/CSI link)")
    burst_start_probability: float = param(0.01, ge=0.0, le=1.0,
                                           doc="per frame outside a burst: a burst of lost frames starts "
                                               "(Gilbert model; chosen: about one burst in 5 s at 20 Hz)")
    burst_mean_frames: float = param(5.0, ge=1.0, le=1e6,
                                     doc="[frames] mean burst length; lengths are geometric (chosen: a quarter "
                                         "second at 20 Hz)")


@configclass
class LatencyConfig:
    """Capture-to-arrival latency with jitter (module doc)."""

    enabled: bool = param(False, doc="draw each frame's latency (replacing the fixed latency_s)")
    mean_s: float = param(0.2, ge=0.0, le=5.0, doc="[s] mean latency (chosen: a companion computer detecting "
                                                   "on full frames, 200 ms)")
    jitter_s: float = param(0.05, ge=0.0, le=5.0, doc="[s] latency std (chosen: +-50 ms)")
    distribution: str = param("normal", choices=("normal", "uniform"),
                              doc="'normal' truncated at 0 (redrawn while negative: the mean and std are the "
                                  "truncated normal's, which differ from mean_s/jitter_s only when mean_s < "
                                  "3 jitter_s) or 'uniform' with that std (clipped at 0)")
    fifo: bool = param(False, doc="keep arrivals in capture order (a frame waits for the one before it); "
                                  "false: frames can overtake each other (the EKF applies every measurement at "
                                  "its capture time either way, within ekf.delay_buffer_s)")


@configclass
class SpikeConfig:
    """Detector latency spikes (module doc)."""

    enabled: bool = param(False, doc="delay some detections much longer")
    probability: float = param(0.02, ge=0.0, le=1.0, doc="probability per frame (chosen)")
    extra_s: float = param(0.5, ge=0.0, le=10.0, doc="[s] extra delay of a spiked frame (chosen: a 0.5 s stall, "
                                                     "e.g. thermal throttling or a garbage collection)")


@configclass
class FalseDetectionConfig:
    """Wrong detections (module doc)."""

    enabled: bool = param(False, doc="inject wrong detections")
    probability: float = param(0.01, ge=0.0, le=1.0, doc="probability per frame (chosen: 1%)")
    wrong_id_fraction: float = param(0.3, ge=0.0, le=1.0,
                                     doc="share of the false detections that are the real tag decoded as another "
                                         "id (another tag of the pad when it has one: the wrong size, a wrong "
                                         "range; else an id not on the pad); the rest are the right id displaced")
    displacement_m: tuple[float, float] = param((1.0, 5.0), ge=0.0, le=1000.0,
                                                doc="[m] range of the displacement of a right-id false detection "
                                                    "(uniform; horizontal in W, uniform direction)")

    def __post_init__(self):
        if self.displacement_m[1] < self.displacement_m[0]:
            raise ValueError(f"displacement_m: {list(self.displacement_m)} must be [least, largest]")


@configclass
class GnssOutageConfig:
    """GNSS outages: the navigation dead-reckons (module doc, :class:`OutageDrift`)."""

    enabled: bool = param(False, doc="GNSS outages")
    start_s: tuple[float, ...] = param((), ge=0.0, doc="[s] outage start times; empty: 'count' random starts")
    count: int = param(1, ge=0, le=1000, doc="random outages (when start_s is empty), uniform in window_s")
    window_s: tuple[float, float] = param((3.0, 10.0), ge=0.0,
                                          doc="[s] random starts are uniform in this window (chosen: while the "
                                              "quadrotor tracks or lands at 6-10 m/s)")
    duration_s: float = param(5.0, gt=0.0, le=3600.0, doc="[s] outage length (chosen: several seconds, a "
                                                          "bridge or an urban canyon)")
    accel_sigma_mps2: tuple[float, float, float] = param(
        (0.05, 0.05, 0.02), ge=0.0, le=10.0,
        doc="[m/s^2] std of the INS's acceleration error per axis, constant over one outage (x, y, z): the "
            "residual accelerometer bias of a consumer MEMS IMU plus gravity leaking through a 0.3 deg tilt "
            "error (9.81 sin 0.3 deg = 0.05); vertical smaller (barometer-aided)")
    vel_random_walk: float = param(0.002, ge=0.0, le=10.0,
                                   doc="[m/s/sqrt(s)] velocity random walk (accelerometer white noise; BMI088-class "
                                       "175 ug/sqrt(Hz) = 0.0017)")
    recover_tau_s: float = param(2.0, gt=0.0, le=600.0,
                                 doc="[s] once fixes return the drift decays critically damped with this time "
                                     "constant (chosen: the INS blends the fixes in over a few seconds, no jump)")

    def __post_init__(self):
        _window_ok(self.window_s)


@configclass
class GustConfig:
    """Discrete 1-cosine gusts (module doc, :func:`one_minus_cosine`)."""

    enabled: bool = param(False, doc="discrete gusts on top of the Gauss-Markov gusts")
    start_s: tuple[float, ...] = param((), ge=0.0, doc="[s] gust start times; empty: 'count' random starts")
    count: int = param(1, ge=0, le=1000, doc="random gusts (when start_s is empty), uniform in window_s")
    window_s: tuple[float, float] = param((3.0, 10.0), ge=0.0, doc="[s] random starts are uniform in this window")
    amplitude_mps: float = param(5.0, ge=0.0, le=100.0, doc="[m/s] peak gust speed (chosen: 5 m/s)")
    duration_s: float = param(2.0, gt=0.0, le=600.0,
                              doc="[s] gust length, start to end (MIL-F-8785C's 2 d_m / airspeed; chosen)")
    azimuth_deg: float | None = param(None, ge=-360.0, le=360.0,
                                      doc="[deg] direction the gust blows towards, from East counter-clockwise "
                                          "(ENU); None: uniform random per gust")
    elevation_deg: float = param(0.0, ge=-90.0, le=90.0, doc="[deg] gust direction above the horizontal")

    def __post_init__(self):
        _window_ok(self.window_s)


@configclass
class FreezeConfig:
    """Frozen camera frames (module doc)."""

    enabled: bool = param(False, doc="deliver a stale image now and then")
    probability: float = param(0.02, ge=0.0, le=1.0, doc="probability per frame that the previous image is "
                                                         "delivered again under the new time stamp (chosen)")


@configclass
class FaultConfig:
    """The ``[faults]`` table: every fault off by default (module doc)."""

    drop: DropConfig = field(default_factory=DropConfig)
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    spike: SpikeConfig = field(default_factory=SpikeConfig)
    false_detection: FalseDetectionConfig = field(default_factory=FalseDetectionConfig)
    gnss_outage: GnssOutageConfig = field(default_factory=GnssOutageConfig)
    gust: GustConfig = field(default_factory=GustConfig)
    freeze: FreezeConfig = field(default_factory=FreezeConfig)

    @property
    def enabled_names(self) -> tuple[str, ...]:
        return tuple(n for n in FAULT_NAMES if getattr(self, n).enabled)

    @property
    def camera_faults(self) -> bool:
        """Whether any fault acts on the camera's frames (all but gnss_outage and gust)."""
        return any(getattr(self, n).enabled for n in ("drop", "latency", "spike", "false_detection", "freeze"))


# ------------------------------------------------------------------ per-frame events


@dataclass(frozen=True, eq=False)
class FalseDetectionEvent:
    """A wrong detection: ``kind`` "displaced" (the right id moved by ``displacement_W``
    (3,) [m] in W) or "wrong-id" (the real tag reported as another id, chosen by ``pick``
    in [0, 1))."""

    kind: str
    displacement_W: np.ndarray
    pick: float


@dataclass(frozen=True)
class FrameFault:
    """What happens to one frame: lost (``dropped``; ``in_burst`` when by a burst), delivered
    stale (``frozen``), its latency [s] (``spiked``: a spike included), a false detection."""

    dropped: bool = False
    in_burst: bool = False
    frozen: bool = False
    latency_s: float = 0.0
    spiked: bool = False
    false: FalseDetectionEvent | None = None


def truncated_normal(mean: float, std: float, rng: np.random.Generator) -> float:
    """A draw of N(mean, std^2) conditioned on >= 0 (redrawn while negative; a point at 0
    after 1000 tries, for means far below 0)."""
    for _ in range(1000):
        x = mean + std * float(rng.standard_normal())
        if x >= 0.0:
            return x
    return 0.0


class CameraFaults:
    """The per-frame fault events (:meth:`next`) of the camera faults in ``cfg``; ``rngs``
    maps each fault's name to its generator (only the enabled ones are drawn from).
    ``base_latency_s`` is the latency without the ``latency`` fault."""

    def __init__(self, cfg: FaultConfig, base_latency_s: float, rngs: dict[str, np.random.Generator]):
        self.cfg, self.base_latency_s, self.rngs = cfg, base_latency_s, rngs
        self.in_burst = False

    def _drop(self) -> tuple[bool, bool]:
        c = self.cfg.drop
        u_iid, u_burst = self.rngs["drop"].random(2)
        if self.in_burst:
            self.in_burst = u_burst >= 1.0 / c.burst_mean_frames   # the burst goes on
        else:
            self.in_burst = u_burst < c.burst_start_probability
        return bool(self.in_burst or u_iid < c.probability), self.in_burst

    def _latency(self) -> float:
        c = self.cfg.latency
        if not c.enabled:
            return self.base_latency_s
        rng = self.rngs["latency"]
        if c.distribution == "uniform":
            half = math.sqrt(3.0) * c.jitter_s
            return max(0.0, float(rng.uniform(c.mean_s - half, c.mean_s + half)))
        return truncated_normal(c.mean_s, c.jitter_s, rng)

    def _false(self) -> FalseDetectionEvent | None:
        c = self.cfg.false_detection
        u, u_kind, az, u_mag, pick = self.rngs["false_detection"].random(5)
        if u >= c.probability:
            return None
        lo, hi = c.displacement_m
        r, a = lo + (hi - lo) * u_mag, 2.0 * math.pi * az
        d = np.array([r * math.cos(a), r * math.sin(a), 0.0])
        d.setflags(write=False)
        return FalseDetectionEvent("wrong-id" if u_kind < c.wrong_id_fraction else "displaced", d, float(pick))

    def next(self) -> FrameFault:
        """The next frame's events."""
        c = self.cfg
        dropped, in_burst = self._drop() if c.drop.enabled else (False, False)
        latency = self._latency()
        spiked = c.spike.enabled and bool(self.rngs["spike"].random() < c.spike.probability)
        if spiked:
            latency += c.spike.extra_s
        false = self._false() if c.false_detection.enabled else None
        frozen = c.freeze.enabled and bool(self.rngs["freeze"].random() < c.freeze.probability)
        return FrameFault(dropped, in_burst, frozen, latency, spiked, false)


# ------------------------------------------------------------------ timed events


def event_starts(start_s: tuple[float, ...], count: int, window_s: tuple[float, float],
                 rng: np.random.Generator) -> tuple[float, ...]:
    """Sorted start times [s]: the given ones, else ``count`` uniform in ``window_s``."""
    if start_s:
        return tuple(sorted(float(s) for s in start_s))
    return tuple(sorted(float(s) for s in rng.uniform(window_s[0], window_s[1], count)))


def one_minus_cosine(tau: float, duration_s: float, amplitude: float) -> float:
    """MIL-F-8785C's discrete gust in time: ``A/2 (1 - cos(2 pi tau / T))`` for ``0 <= tau
    <= T`` (the standard's ``x / d_m`` is ``2 tau / T``: the gust peaks at ``T/2``), else 0."""
    if tau < 0.0 or tau > duration_s:
        return 0.0
    return 0.5 * amplitude * (1.0 - math.cos(2.0 * math.pi * tau / duration_s))


@dataclass(frozen=True, eq=False)
class Gust:
    """One discrete gust: start ``t0`` [s], length ``duration_s`` [s], peak ``amplitude_mps``
    [m/s] along the unit vector ``direction_W`` (3,) in W."""

    t0: float
    duration_s: float
    amplitude_mps: float
    direction_W: np.ndarray

    def velocity_W(self, t: float) -> np.ndarray:
        return one_minus_cosine(t - self.t0, self.duration_s, self.amplitude_mps) * self.direction_W


class DiscreteGusts:
    """The gusts of ``cfg`` (times and directions drawn from ``rng`` at construction);
    :meth:`velocity_W` sums them at a time."""

    def __init__(self, cfg: GustConfig, rng: np.random.Generator):
        starts = event_starts(cfg.start_s, cfg.count, cfg.window_s, rng)
        el = math.radians(cfg.elevation_deg)
        gusts = []
        for t0 in starts:
            az = math.radians(cfg.azimuth_deg) if cfg.azimuth_deg is not None else 2.0 * math.pi * float(rng.random())
            d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
            d.setflags(write=False)
            gusts.append(Gust(t0, cfg.duration_s, cfg.amplitude_mps, d))
        self.gusts = tuple(gusts)

    def velocity_W(self, t: float) -> np.ndarray:
        """The gusts' wind (3,) [m/s] in W at ``t`` [s]."""
        v = np.zeros(3)
        for g in self.gusts:
            if g.t0 <= t <= g.t0 + g.duration_s:
                v = v + g.velocity_W(t)
        return v


# ------------------------------------------------------------------ GNSS outage


class OutageDrift:
    """The navigation's extra error from GNSS outages (:class:`GnssOutageConfig`).

    During an outage the INS integrates an acceleration error, a constant ``b`` per
    outage (``b ~ N(0, accel_sigma_mps2^2)`` per axis) plus white noise (velocity random
    walk ``q``): ``e_v(s) = e_v0 + b s + q W(s)``, ``e_p`` its integral, stepped exactly
    (the position increment of a Wiener process over ``h`` is ``h/2 dW + sqrt(h^3/12) n``).
    The reported 1-sigma grows as ``sqrt(s0^2 + sigma_b^2 s^4 / 4 + q^2 s^3 / 3)``. When
    the fixes return at ``t_e`` the error decays critically damped, continuous in position
    and velocity: ``e_p(s) = (e_p(t_e) + (e_v(t_e) + e_p(t_e) / tau) s) e^{-s/tau}``, and the
    reported sigma as ``sigma(t_e) (1 + s/tau) e^{-s/tau}``.

    :meth:`advance` to the plant's time (times must not decrease), then read ``e_p`` (3,)
    [m], ``e_v`` (3,) [m/s], ``sigma`` (3,) [m] and ``in_outage``."""

    def __init__(self, cfg: GnssOutageConfig, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng
        starts = event_starts(cfg.start_s, cfg.count, cfg.window_s, rng)
        self.intervals = _merge([(s, s + cfg.duration_s) for s in starts])
        self.e_p, self.e_v, self.sigma = np.zeros(3), np.zeros(3), np.zeros(3)
        self.in_outage = False
        self._t: float | None = None
        self._b = np.zeros(3)
        self._entry: tuple[float, np.ndarray] | None = None     # (start, sigma at start)
        self._exit: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None   # (t_e, e_p, e_v, sigma)

    def outage_at(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.intervals)

    def advance(self, t: float) -> None:
        """Move the drift on to ``t`` [s]."""
        if self._t is not None and t < self._t:
            raise ValueError(f"OutageDrift.advance: t={t!r} s is before {self._t!r} s")
        out = self.outage_at(t)
        if self.in_outage:                                # dead-reckoned up to t (the first tick with
            self._drift(t - self._t)                      # fixes back included: they arrive with it)
            self._grow_sigma(t)
        if out and not self.in_outage:                    # fixes lost: a new acceleration error
            self._b = np.asarray(self.cfg.accel_sigma_mps2, dtype=float) * self.rng.standard_normal(3)
            self._entry, self._exit = (t, self.sigma.copy()), None
            self._grow_sigma(t)
        elif self.in_outage and not out:                  # fixes back: converge from here
            self._exit = (t, self.e_p.copy(), self.e_v.copy(), self.sigma.copy())
        if not out and self._exit is not None:
            self._recover(t)
        self.in_outage, self._t = out, t

    def _grow_sigma(self, t: float) -> None:
        s = t - self._entry[0]
        q, sb = self.cfg.vel_random_walk, np.asarray(self.cfg.accel_sigma_mps2, dtype=float)
        self.sigma = np.sqrt(self._entry[1] ** 2 + sb ** 2 * s ** 4 / 4.0 + q * q * s ** 3 / 3.0)

    def _drift(self, h: float) -> None:
        if h <= 0.0:
            return
        q = self.cfg.vel_random_walk
        n = self.rng.standard_normal((2, 3))
        dW = math.sqrt(h) * n[0]
        iW = 0.5 * h * dW + math.sqrt(h ** 3 / 12.0) * n[1]
        self.e_p = self.e_p + self.e_v * h + 0.5 * self._b * h * h + q * iW
        self.e_v = self.e_v + self._b * h + q * dW

    def _recover(self, t: float) -> None:
        t_e, p0, v0, s0 = self._exit
        tau = self.cfg.recover_tau_s
        s = t - t_e
        e = math.exp(-s / tau)
        c = v0 + p0 / tau
        self.e_p = (p0 + c * s) * e
        self.e_v = (v0 - c * s / tau) * e
        self.sigma = s0 * (1.0 + s / tau) * e


def _merge(intervals: list[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Overlapping [start, end) intervals merged, sorted."""
    out: list[list[float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return tuple((a, b) for a, b in out)
