"""Camera faults applied between the camera and the flight software (``[faults]``).

:class:`FaultInjector` takes each captured :class:`~alight.eval.cameras.CameraFrame`
and the event the seeded generator (:class:`alight.scenes.faults.CameraFaults`) drew for
it, and returns what reaches the flight software: nothing (a lost frame), the previous
delivered image and detections under the new time stamp (frozen), or the frame with a
false detection in it, with its arrival time (latency, jitter, spikes). The camera
always captures (and renders) every frame, so its own noise stream is the same with or
without faults.

False detections. A right-id one is the frame's target detection (or, when the tag was
not detected, the tag at its true pose: the simulator knows it) displaced by the event's
horizontal displacement in W, its corners projected from the displaced pose (they may
lie outside the image: the flight software does not check). A wrong-id one is the real
tag decoded as another id: another tag of the pad when there is one (its pose scaled by
the size ratio, as PnP with the claimed tag's size gives: a wrong range), else an id
not on the pad, which the flight software ignores (then the frame's target is another
pad tag it holds, else none). The false detection replaces the real one in the frame's
detections; the detector's own window (rendered variants) is not moved by it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..detector.pipeline import FrameDetections
from ..detector.types import Detection
from ..render.camera import intrinsics, project
from ..scenes import tags as _tags
from ..scenes.faults import CameraFaults, FalseDetectionEvent, FaultConfig
from ..scenes.scenario import WorldState
from .cameras import CameraFrame

__all__ = ["FaultTag", "FaultInjector"]


@dataclass(frozen=True)
class FaultTag:
    """What the faults did to one delivered frame: its latency [s] (capture to arrival),
    whether a spike is in it, whether it is a frozen (stale) frame, and the kind of false
    detection in it ("displaced", "wrong-id" or None)."""

    latency_s: float
    spiked: bool = False
    frozen: bool = False
    false_kind: str | None = None


class FaultInjector:
    """The camera faults of ``faults`` (module doc) for a pad ``design`` seen through
    ``camera`` (a :class:`~alight.render.camera.CameraConfig`); ``rngs``: one generator
    per fault name; ``base_latency_s``: the loop's fixed latency. Counts what it did
    (:meth:`counts`) and, fed back by the loop (:meth:`note_false`), what became of the
    false detections."""

    def __init__(self, faults: FaultConfig, base_latency_s: float, design: _tags.PadDesign, camera,
                 rngs: dict[str, np.random.Generator]):
        self.cfg = faults
        self.events = CameraFaults(faults, base_latency_s, rngs)
        self.design = design
        self.levels = {(t.family, t.tag_id): i for i, t in enumerate(design.tags)}
        self.specs = {(t.family, t.tag_id): t for t in design.tags}
        self.K = intrinsics(camera)
        self.last: CameraFrame | None = None   # the last delivered (not lost) frame
        self.last_arrival = -math.inf
        self._in_burst = False
        self.n = dict.fromkeys(("frames_dropped", "frames_dropped_in_bursts", "drop_bursts", "frames_frozen",
                                "latency_spikes", "false_detections_injected", "false_detections_accepted",
                                "false_detections_gated", "false_detections_unused", "arrivals_out_of_order"), 0)

    def deliver(self, frame: CameraFrame, world: WorldState) -> tuple[CameraFrame | None, float, FaultTag | None]:
        """(delivered frame or None when lost, arrival time [s], what was done) for
        ``frame`` captured in ``world`` (truth: only to place a false detection)."""
        ev = self.events.next()
        n = self.n
        if ev.dropped:
            n["frames_dropped"] += 1
            n["frames_dropped_in_bursts"] += ev.in_burst
            n["drop_bursts"] += ev.in_burst and not self._in_burst
            self._in_burst = ev.in_burst
            return None, math.nan, None
        self._in_burst = False
        frozen, false_kind, out = ev.frozen and self.last is not None, None, frame
        if frozen:   # the previous image again: its (stale) detections, under the new stamp
            n["frames_frozen"] += 1
            out = CameraFrame(frame.t, self.last.detections, self.last.image, frame.render_s)
        elif ev.false is not None:
            fd = self._false_detection(frame.detections, ev.false, world)
            if fd is not None:
                out, false_kind = dataclasses.replace(frame, detections=fd), ev.false.kind
                n["false_detections_injected"] += 1
        if not frozen:
            self.last = out
        t_arrival = frame.t + ev.latency_s
        if self.cfg.latency.fifo:
            t_arrival = max(t_arrival, self.last_arrival)
        n["arrivals_out_of_order"] += t_arrival < self.last_arrival
        self.last_arrival = max(self.last_arrival, t_arrival)
        n["latency_spikes"] += ev.spiked
        return out, t_arrival, FaultTag(round(t_arrival - frame.t, 9), ev.spiked, frozen, false_kind)

    def note_false(self, measured: bool, status: str | None) -> None:
        """What the flight software did with a frame holding a false detection: ``measured``
        (its target gave a measurement) and the EKF's update status."""
        if measured and status in ("updated", "initialised"):
            self.n["false_detections_accepted"] += 1
        elif measured and status == "gated":
            self.n["false_detections_gated"] += 1
        else:   # an id off the pad, kept pending to initialise, too old, ...
            self.n["false_detections_unused"] += 1

    def counts(self) -> dict:
        return dict(self.n)

    # ------------------------------------------------------------ false detections
    def _base(self, fd: FrameDetections, world: WorldState) -> tuple[Detection, _tags.TagSpec] | None:
        """The detection a false one is made from: the frame's target detection, else the
        pad's outermost tag at its true pose (None when it is behind the camera)."""
        d = fd.chosen
        if d is not None and d.T_CF is not None and (d.family, d.tag_id) in self.specs:
            return d, self.specs[(d.family, d.tag_id)]
        spec = self.design.tags[0]
        T_CF = np.linalg.inv(world.T_WC) @ world.T_WF
        if T_CF[2, 3] <= 0.1:
            return None
        c = self._corners(spec, T_CF)
        return Detection(spec.family, spec.tag_id, c, c.mean(axis=0), 0, 100.0, T_CF), spec

    def _corners(self, spec: _tags.TagSpec, T_CF: np.ndarray) -> np.ndarray:
        return project(self.K, _tags.tag_corners_F(spec) @ T_CF[:3, :3].T + T_CF[:3, 3])

    def _false_detection(self, fd: FrameDetections, ev: FalseDetectionEvent, world: WorldState) -> FrameDetections | None:
        base = self._base(fd, world)
        if base is None:
            return None
        d, spec = base
        T = np.array(d.T_CF, dtype=float)
        if ev.kind == "displaced":
            T[:3, 3] += world.T_WC[:3, :3].T @ ev.displacement_W   # moved in W, expressed in C
            c = self._corners(spec, T)
            false = Detection(d.family, d.tag_id, c, c.mean(axis=0), 0, d.margin, T)
        else:
            others = [t for t in self.design.tags if (t.family, t.tag_id) != (d.family, d.tag_id)]
            if others:
                other = others[min(int(ev.pick * len(others)), len(others) - 1)]
                T[:3, 3] *= other.size / spec.size                # same corners, the claimed tag's size
                false = Detection(other.family, other.tag_id, d.corners_px, d.center_px, 0, d.margin, T)
            else:
                false = Detection(d.family, self._id_off_pad(d, ev.pick), d.corners_px, d.center_px, 0, d.margin,
                                  None)
        kept = tuple(x for x in fd.detections if (x.family, x.tag_id) != (d.family, d.tag_id)
                     and (x.family, x.tag_id) != (false.family, false.tag_id))
        dets = kept + (false,)
        ours = [x for x in dets if (x.family, x.tag_id) in self.levels and x.T_CF is not None]
        chosen = false if false in ours else (max(ours, key=lambda x: self.levels[(x.family, x.tag_id)])
                                              if ours else None)
        return dataclasses.replace(fd, detections=dets, chosen=chosen)

    def _id_off_pad(self, d: Detection, pick: float) -> int:
        n = _tags.family_layout(d.family).ncodes
        i = (d.tag_id + 1 + int(pick * 100)) % n
        while (d.family, i) in self.levels:
            i = (i + 1) % n
        return i
