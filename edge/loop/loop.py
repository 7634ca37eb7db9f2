"""The loop: events in, a fused fix out. ``Loop.handle(event)`` is the only dispatch; the
live driver (:mod:`.service`, ``edge run``) and the replay driver (:mod:`.replay`, ``edge
replay``) both feed it, so what replay measures is what the robot runs.

Frames: positions in the loop's plane (:class:`~edge.geodesy.Plane`: the ENU frame of the map's
datum, or of the first fix where the drive begins far from the map), metres; headings true,
degrees clockwise from north. Vision works in the map's plane; the loop converts.

Per sensor (the adapters in :mod:`edge.adapters` turn raw input into measurements):
- GPS: the receiver's indicators, the fix's NIS against the filter (tested, not applied) and
  its disagreement with a recent vision fix go to the GPS monitor first; only a trusted
  receiver (ok or suspect) updates the filter, with its position and, where that was accepted,
  its speed and course (the speed alone when slow). The first trusted fix places the filter.
- Compass: averaged true headings at ``compass.update_hz``; the field's magnitude and (while
  GPS or vision confirm the filter's heading) the gate's verdicts feed the compass monitor; a
  disturbed compass is left out; a compass refused again and again with nothing else
  confirming the heading resets it (the filter lost a fast turn).
- Vision: the configured method's pose with its own covariance (:mod:`edge.adapters.vision`);
  where it gives none, the first of ``vision.fuse_fallback`` that does (one fix a frame).
  Where GPS is not trusted and ``reset_after`` landmark-confirmed fixes that agree with one
  another are refused by the gate within ``reset_window_s``, the filter has lost its way: it
  is moved onto vision (a filter reset), counted and published.

Off the map (:mod:`edge.map.footprint`): where the newest GPS fix or the filter places the robot
outside the map's footprint (by more than three of its own sigmas), vision sleeps (the drivers
ask :meth:`Loop.vision_wanted`) and no vision fix is fused; a GPS fix off the map that meets a
filter only vision placed overrules that placement instead of being condemned by it. A vision
fix needs this frame's place match (``vision.min_support`` inliers; ``init_min_support`` to
place the filter): detections alone never confirm a fix. Every refusal is counted.

Stale sources (times on the loop's clock, judged at each :meth:`Loop.state`, so within one
output period of the stated time; each a health transition with its reason, counted in
``counts``): GPS ``lost`` after ``health.timeout_s`` (2 s) without an epoch (``gps_silent``);
compass ``stale`` after ``compass_health.stale_s`` (1 s, at least 3 output periods) without a
reading, ``absent`` where none came at all since the loop's first event, ``frozen`` after
``compass_health.frozen_samples`` identical readings (``compass_stale``, ``compass_absent``,
``compass_frozen``): none of them is trusted, so the filter's heading runs on its own and its
sigma grows; camera ``stale`` after ``camera.stale_s`` (2 s) without a frame, ``absent`` where a
camera is configured and none came in ``FIRST_VISION_S`` (``camera_stale``, ``camera_absent``; see
:class:`CameraWatch`). Each recovers when its data return (the compass after
``compass_health.recover_s`` of fresh readings).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, replace

import numpy as np

from ..adapters.compass import CompassAdapter, CompassSample
from ..angles import circular_mean_deg
from ..compass.heading import magnetic_heading_deg
from ..compass.learning import CompassLearning, tilt_heading_sigma_deg
from ..compass.motor import MotorFieldProbe
from ..compass.tilt import TiltEstimator
from ..adapters.gps import GpsAdapter, GpsReading, fix_from_gga
from ..adapters.odometry import OdometryAdapter
from ..adapters.vision import VisionAdapter
from ..fusion.compass_health import DATA_FAULTS, CompassHealth
from ..fusion.ekf import FusionFilter
from ..fusion.gps_health import GpsHealth, Transition
from ..fusion.measurements import YAW_RATE, Measurement
from ..geodesy import Datum, Plane
from ..lever_arm import LeverArm
from ..localization.suite import Prior
from .config import LoopConfig
from .events import AccelEvent, CompassEvent, FrameEvent, GgaEvent, GpsEpochEvent, OdometryEvent, VisionEvent
from .jump import MeasuredJump

CONTRIBUTION_WINDOW_S = 2.0   # a sensor counts as feeding the fix if it updated the filter this recently
COMPASS_REFUSALS_TO_RESET = 3   # a trusted compass refused this often in a row, nothing else measuring the heading:
                                # the filter lost it (a turn it overshot), not the compass
MOTOR_REPORT_DEG = 3.0        # a motor term (learned, or seen at stops) above this at full speed is reported
COMPASS_RECENT_S = 1.0        # a compass heading this recent may set the heading of a first fix
PRIOR_MAX_SIGMA_M = 10.0      # the filter offers vision its position while at least this certain
WEAK_FIRST_S = 1.0            # a vision fix this close (s) to the first GPS fix refines it (too weak alone)
GPS_PLACES_S = 3.0            # a GPS fix this recent says where the robot is, for the map's footprint
OFF_MAP_SIGMAS = 3.0          # off the map: farther than this many of the source's sigmas past its edge
JUMP_WITNESS_S = 3.0          # a dispute begun this soon after the last GPS fix the filter took: a jump
JUMP_SIGMAS = 3.0             # a receiver's offset from the filter this close (combined sigmas) to the jump
                              # vision measured: still that jump (Loop._still_the_jump)
GPS_SCALE_REPORT = 1.5        # the GPS model's learned scale past this, once learned over a whole window
                              # (health.nis_adapt_tau_s), is reported (once): the preset does not fit
ODOMETRY_SPANS = 2048          # the newest fused odometry steps kept (about 200 s at 10 frames/s)
                              # (a car or a pedestrian over the ground hides it for a second or so)
FIRST_VISION_S = 10.0         # a configured camera without a frame (or a vision result: the first may
                              # take the models' warm-up) this long after the start: absent


@dataclass(frozen=True)
class FusedState:
    """The filter's fix at time ``t`` (s, the loop's clock)."""

    t: float
    east_m: float
    north_m: float
    heading_deg: float
    cov_en: np.ndarray
    heading_sigma_deg: float
    speed_mps: float
    gps_state: str
    compass_state: str
    mode: str                         # gps+vision, gps, vision, dead-reckoning, none
    initialised: bool
    camera_state: str = "unwatched"   # ok, stale, absent; unwatched: no camera configured and none seen
    resets: int = 0                   # times the filter was placed again after its first fix (the output
                                      # track follows such a jump at once and flags it)

    @property
    def sigma_m(self) -> float:
        return math.sqrt(max(0.5 * float(np.trace(self.cov_en)), 0.0))


@dataclass(frozen=True)
class HealthEvent:
    t: float
    sensor: str
    old: str
    new: str
    reason: str

    def to_json(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class NisSample:
    """One measurement's normalised innovation squared against the filter, at its time."""

    sensor: str
    t: float
    nis: float
    dof: int
    accepted: bool


def _fix_terms(m: Measurement) -> tuple[float, float, float, float, float]:
    """A vision fix's east, north (ENU m), heading (deg true), whole position sigma (m: its own and,
    against a map model, the model's placement) and heading sigma (deg)."""
    return (float(m.z[0]), float(m.z[1]), math.degrees(float(m.z[2])) % 360.0,
            math.hypot(math.sqrt(m.r[0, 0]), m.map_sigma_m), math.degrees(math.sqrt(m.r[2, 2])))


def mode_of(recent: set[str], initialised: bool) -> str:
    """Which sensors feed the fix: ``recent`` are those that updated the filter lately."""
    if not initialised:
        return "none"
    if "gps" in recent and "vision" in recent:
        return "gps+vision"
    for k in ("gps", "vision"):
        if k in recent:
            return k
    return "dead-reckoning"


@dataclass(frozen=True)
class RefusedFix:
    t: float
    east_m: float
    north_m: float
    sigma_m: float
    heading_deg: float
    sigma_heading_deg: float


class VisionResetPolicy:
    """Landmark-confirmed vision fixes that the gate refuses: ``reset_after`` of them within
    ``reset_window_s`` that tell one story (each within 3 sigma, plus 1.5 m/s of motion, of the
    one before) mean the filter, not vision, is lost."""

    def __init__(self, reset_after: int, window_s: float):
        self.reset_after, self.window_s = reset_after, window_s
        self.refused: deque[RefusedFix] = deque(maxlen=max(reset_after, 1))

    def clear(self) -> None:
        self.refused.clear()

    def refuse(self, fix: RefusedFix) -> RefusedFix | None:
        """Note a refused fix; the one to reset onto where the story holds, else None."""
        self.refused.append(fix)
        while self.refused and fix.t - self.refused[0].t > self.window_s:
            self.refused.popleft()
        if len(self.refused) < self.reset_after:
            return None
        r = list(self.refused)
        for a, b in zip(r, r[1:]):
            reach = 3.0 * math.hypot(a.sigma_m, b.sigma_m) + 1.5 * (b.t - a.t)
            if math.hypot(b.east_m - a.east_m, b.north_m - a.north_m) > reach:
                return None
        self.refused.clear()
        return fix


class CameraWatch:
    """The camera's frames: ``ok``, ``stale`` (no frame for ``stale_s``), ``absent`` (none in the
    first ``FIRST_VISION_S``, where a camera is configured: a driver that reports no frames waits for
    vision's first result, which may take the models' warm-up) or ``unwatched`` (none configured
    and none seen yet; the first frame makes it ``ok`` in silence). Frames are known from those the
    driver reports (:class:`~.events.FrameEvent`) and from vision's results (their frame's time).
    Where the driver reports none, vision's results are the only sign, and they stop while vision
    sleeps off the map: the watch then pauses (the silence is counted from waking)."""

    def __init__(self, stale_s: float, expected: bool):
        self.stale_s = stale_s
        self.state = "ok" if expected else "unwatched"
        self.transitions: list[Transition] = []
        self.reported = False                 # the driver reports its frames
        self._seen = False
        self._since: float | None = None      # silence is counted from here

    def start(self, t: float) -> None:
        if self._since is None:
            self._since = t

    def frame(self, t: float, reported: bool) -> None:
        self.reported |= reported
        self._seen = True
        self._since = t if self._since is None else max(self._since, t)
        if self.state == "unwatched":
            self.state = "ok"
        elif self.state != "ok":
            self.transitions.append(Transition(t, self.state, "ok", "frames again"))
            self.state = "ok"

    def tick(self, t: float, vision_awake) -> None:
        """``vision_awake``: a callable, whether vision runs at ``t`` (asked only where needed)."""
        if self.state == "unwatched" or self._since is None:
            return
        if not self.reported and not vision_awake():
            self._since = max(self._since, t)
            return
        silent = t - self._since
        if not self._seen:
            if silent > max(self.stale_s, FIRST_VISION_S) and self.state != "absent":
                self.transitions.append(Transition(t, self.state, "absent", f"no camera frame or vision result in "
                                                   f"the {silent:.1f} s since the start"))
                self.state = "absent"
        elif silent > self.stale_s and self.state != "stale":
            what = "camera frame" if self.reported else "vision result (the driver reports no frames)"
            self.transitions.append(Transition(t, self.state, "stale", f"no {what} for {silent:.1f} s"))
            self.state = "stale"


class Loop:
    """The loop's state and policy. ``sinks``: objects with ``gps(reading)``,
    ``vision(result)`` and ``fused(state, health_events, status)`` (the publisher, a replay
    trace); each is told what the loop saw and did."""

    def __init__(self, plane: Plane | Datum, config: LoopConfig | None = None, sinks: tuple = (), footprint=None,
                 nis_history: int | None = None, event_history: int | None = None):
        """``plane``: the loop's :class:`~edge.geodesy.Plane` (the map's datum, moved to the first
        fix where that lies far from it), or a fixed datum; ``footprint``: the map's
        (:class:`~edge.map.footprint.Footprint`, in the map's plane); None: vision is trusted
        everywhere (tests of the filter alone). ``nis_history``: the NIS samples kept per sensor
        (the newest; None: all, for a replay's report; a service that runs for days keeps a bound);
        ``event_history``: likewise the health events kept in ``events`` (the newest; every one
        still reaches the sinks, and ``events_total`` counts them all)."""
        self.plane = Plane.of(plane)
        self.footprint = footprint
        self.config = config = config or LoopConfig()
        self.filter = FusionFilter(config.filter)
        self.gps = GpsAdapter(self.plane, config.gps)
        # a tilt-compensated heading's sigma: the level chip's and the accelerometer's residual tilt
        self.compass = CompassAdapter(config.compass, math.hypot(config.compass.sigma_deg, tilt_heading_sigma_deg(
            config.imu.tilt_residual_deg, config.compass.inclination_deg)))
        self.tilt = TiltEstimator()               # fed where an accelerometer is fitted (or recorded)
        self.arm = LeverArm(config.camera.forward_m, config.camera.left_m)     # the camera's, from the reference
        self.vision = VisionAdapter(config.vision, self.arm)
        self.odometry = OdometryAdapter(config.odometry)
        self.gps_health = GpsHealth(config.health)
        self.compass_health = CompassHealth(config.compass_health, 1.0 / config.compass.rate_hz)
        self.camera = CameraWatch(config.camera.stale_s, bool(config.camera.source))
        self.resets = VisionResetPolicy(config.vision.reset_after, config.vision.reset_window_s)
        self.sinks = list(sinks)
        self._dispatch = {GgaEvent: self._on_gga, GpsEpochEvent: self._on_gps, CompassEvent: self._on_compass,
                          AccelEvent: self._on_accel,
                          VisionEvent: self._on_vision, FrameEvent: self._on_frame,
                          OdometryEvent: self._on_odometry}
        self.events: list[HealthEvent] | deque = [] if event_history is None else deque(maxlen=event_history)
        self.events_total = 0                    # every event said, kept or not
        self.counts: Counter = Counter()
        self.nis: dict[str, list[NisSample]] = defaultdict(list if nis_history is None
                                                           else (lambda: deque(maxlen=nis_history)))
        self.last_update: dict[str, float] = {}
        self.heading_known = False
        self.last_compass_true: tuple[float, float] | None = None   # (t, deg) of a trusted reading
        self._compass_magnetic: float | None = None                  # the newest reading (deg), for vision
        self._gga: tuple | None = None            # (time of day, accepted) of the GGA taken early
        self._compass_refused = 0
        self._vision_last: tuple[float, float, float, float] | None = None   # t, e, n, sigma (accepted)
        self._gps_last: tuple[float, float, float, float] | None = None      # t, e, n, sigma of the newest fix
        self._gps_disputed = False               # ... which the filter disputes (degraded on innovations alone)
        self._placed_by_vision = False           # the filter's position came from vision and no GPS since
        self._placed_against_gps = False         # ... by vision fixes that beat GPS fixes then arriving
        self._weak_first: Measurement | None = None    # the newest vision fix too weak to place the filter alone
        self._seen = {"gps": 0, "compass": 0, "camera": 0}
        self.learning = CompassLearning() if config.compass.learn else None
        self._compass_raw: deque = deque(maxlen=max(8, int(config.compass.rate_hz)))   # (t, raw magnetic deg), 1 s
        self._motor_reported = False
        self.motor_probe = MotorFieldProbe()     # the motors' field, seen at the robot's stops
        self._speed_mps = 0.0                    # the filter's speed at the newest compass measurement
        self._odometry_spans: deque = deque(maxlen=ODOMETRY_SPANS)   # (t0, t1) of fused odometry steps (s)
        self._reanchored_at: float | None = None    # the last re-anchor on disputed GPS, until vision confirms one
        self._jump: MeasuredJump | None = None   # the disputed receiver's offsets from the filter as vision
        #                                          had just confirmed it, in the dispute begun at its ``since``
        self._gps_fused_arrival = -math.inf      # when the newest GPS fix the filter took arrived (s)
        self._vision_placed_at = -math.inf       # when vision last placed the filter (s, arrival)
        self.gps_scale_seen = {"max": 1.0, "seconds_scaled": 0.0, "reported_at": None}   # health.nis_adapt_tau_s
        self._gps_last_scaled: float | None = None
        self._unpublished: list[HealthEvent] = []   # said since the last output epoch (publish sends them)

    # -- the one dispatch ----------------------------------------------------------------------
    def handle(self, event) -> None:
        try:
            handler = self._dispatch[type(event)]
        except KeyError:
            raise TypeError(f"the loop takes no {type(event).__name__}") from None
        self.compass_health.start(event.t)
        self.camera.start(event.t)
        handler(event)

    @property
    def initialised(self) -> bool:
        return self.filter.initialised

    @property
    def datum(self) -> Datum:
        return self.plane.datum

    @property
    def last_compass_magnetic(self) -> float | None:
        """The newest compass reading (magnetic deg) for vision; None while the compass is frozen,
        stale or absent."""
        return None if self.compass_health.state in DATA_FAULTS else self._compass_magnetic

    def _say(self, event: HealthEvent) -> None:
        self.events.append(event)
        self._unpublished.append(event)
        self.events_total += 1

    def _log_transitions(self) -> None:
        for sensor, monitor in (("gps", self.gps_health), ("compass", self.compass_health), ("camera", self.camera)):
            for tr in monitor.transitions[self._seen[sensor]:]:
                self._say(HealthEvent(tr.t, sensor, tr.old, tr.new, tr.reason))
                if tr.new in DATA_FAULTS:
                    self.counts[f"{sensor}_{tr.new}"] += 1
                elif sensor == "gps" and tr.new == "lost" and tr.reason.startswith("no GPS epoch"):
                    self.counts["gps_silent"] += 1
            if isinstance(self.events, deque):   # bounded (a service): said, the monitor need not keep them
                del monitor.transitions[:]
            self._seen[sensor] = len(monitor.transitions)

    def _update(self, m: Measurement):
        res = self.filter.update(m)
        if math.isfinite(res.nis):
            self.nis[m.sensor].append(NisSample(m.sensor, m.t_valid, res.nis, m.dof, res.accepted))
        return res

    # -- GPS ----------------------------------------------------------------------------------
    def _on_gga(self, ev: GgaEvent) -> None:
        """A GGA as it arrives (``gps.early_gga``): its position and indicators go in at once; the
        epoch's speed and course follow with the epoch (at 4800 baud about 0.6 s later)."""
        if not self.config.gps.early_gga:
            return
        reading = self.gps.reading(fix_from_gga(ev.gga), ev.t)
        self._gga = (ev.gga.time, self._position(reading))

    def _on_gps(self, ev: GpsEpochEvent) -> None:
        self.counts["gps_epochs"] += 1
        fix = ev.fix
        reading = self.gps.reading(fix, ev.t)
        early = self.config.gps.early_gga and self._gga is not None and fix.time_of_day is not None \
            and fix.time_of_day == self._gga[0]
        accepted = self._gga[1] if early else self._position(reading)
        for sink in self.sinks:
            sink.gps(reading)
        self._learn(reading)
        if accepted and reading.motion is not None:
            res = self._update(reading.motion)
            if res.accepted and reading.moving:
                self.heading_known = True
                self.last_update["gps_course"] = reading.t_valid     # a course: it confirms the heading

    def _position(self, r: GpsReading) -> bool:
        """The monitor's verdict on a reading and its position into the filter where GPS is
        trusted; whether the filter took it."""
        if r.position is None:
            self.gps_health.assess(r.epoch)
            self._log_transitions()
            return False
        self._gps_last = (r.t_valid, r.east_m, r.north_m, max(r.sigma_m, 1.0))
        self._gps_disputed = False
        if self.plane.moved and not self.counts["plane_moved"]:
            self.counts["plane_moved"] += 1
            d = self.plane.datum
            self._say(HealthEvent(r.t_arrival, "filter", "map plane", "own plane",
                                           f"first fix {self.plane.far_m / 1000:.0f}+ km from the map's datum: the "
                                           f"loop's plane moved to {d.lat_deg:.6f}, {d.lon_deg:.6f}"))
        if self.initialised and self._placed_by_vision and not self._placed_against_gps and \
                self._off_map(r.east_m, r.north_m, r.sigma_m):
            verdict = self.gps_health.assess(r.epoch)      # the receiver's own indicators only
            self._log_transitions()
            if verdict in ("ok", "suspect"):
                # the GPS places the robot off the map that vision placed it on: the map was wrong
                self.filter.initialise(r.t_valid, r.east_m, r.north_m, r.sigma_m, reason="GPS off the map "
                                       "overrules a placement by vision", keep_motion=False)
                self._placed_by_vision = False
                self._jump = None
                self.counts["vision_placement_overruled"] += 1
                self._say(HealthEvent(r.t_arrival, "filter", "vision", "gps",
                                               "a GPS fix off the map overruled vision's placement"))
            return False
        if not self.initialised:
            verdict = self.gps_health.assess(r.epoch)
            self._log_transitions()
            if verdict not in ("lost", "degraded"):
                compass = self.last_compass_true
                use = compass is not None and r.t_valid - compass[0] < COMPASS_RECENT_S
                weak = self._weak_first
                weak = weak if weak is not None and abs(r.t_valid - weak.t_valid) <= WEAK_FIRST_S else None
                self.filter.initialise(r.t_valid if weak is None else min(r.t_valid, weak.t_valid),
                                       r.east_m, r.north_m, r.sigma_m,
                                       *((compass[1], self.config.compass.heading_sigma_deg) if use else ()),
                                       reason="first GPS fix", from_compass=use)
                self.heading_known = use
                self._placed_by_vision = False
                self.counts["initialised_by_gps"] += 1
                if weak is not None and self._update(weak).accepted:
                    # a vision fix too weak to place the filter alone (a look-alike could give as
                    # many inliers), within the filter's gate of the first GPS fix: the receiver
                    # says which place it is, the fix says where in it, as any fix once placed
                    self.counts["first_fix_refined_by_vision"] += 1
                    # only verified fixes are kept weak; the compass learns nothing from it: the
                    # filter's motion is not known yet
                    self._vision_taken(weak, verified=True, learn=False)
                self._weak_first = None
            return False
        position = self._gps_scaled(r.position)
        test = self.filter.test(position)
        disagreement = None
        if self._vision_last is not None and r.t_valid - self._vision_last[0] <= 1.0:
            _, ve, vn, vs = self._vision_last
            disagreement = math.hypot(r.east_m - ve, r.north_m - vn) / math.hypot(r.sigma_m, vs)
            since = self.gps_health.nis_degraded_since
            if not self.gps_health.trusted and since is not None and \
                    disagreement > self.config.health.vision_disagree_sigma and \
                    self._gps_fused_arrival >= since - JUMP_WITNESS_S and \
                    (not self._placed_by_vision or since <= self._vision_placed_at):
                # the receiver was fused up to its dispute, which began while the filter's place
                # was its own (before any move onto vision: not a receiver disputing a place that
                # vision's refused fixes chose, a look-alike perhaps), and vision disagrees with
                # it now: vision saw it jump, and measures by how much
                if self._jump is None or self._jump.since != since:
                    self._jump = MeasuredJump(since)     # a new dispute
                self._jump.add(r.t_valid, *self._offset_from_filter(r))    # from the place vision has just confirmed
        self.gps_health.assess(r.epoch, nis=test.nis if np.isfinite(test.nis) else None,
                               vision_disagreement_sigma=disagreement)
        self._learned_gps_scale(r)
        self._log_transitions()
        self._gps_disputed = self.gps_health.nis_degraded_since is not None
        if not self.gps_health.trusted:
            since = self.gps_health.nis_degraded_since
            quiet = self.config.health.reanchor_s
            if since is not None and self._dispute_weight_s(since, r.t_arrival) >= quiet and \
                    not self._still_the_jump(r):
                # only the filter's own dead reckoning disputes a receiver that says it is fine
                self.filter.initialise(r.t_valid, r.east_m, r.north_m,
                                       r.sigma_m * math.sqrt(self.filter.gps_scale), reason="re-anchored on GPS",
                                       keep_motion=True)
                self.gps_health.forget_innovations()
                self._gps_disputed = False               # the fix is the filter's place now
                self._reanchored_at = r.t_valid
                self._jump = None
                self._placed_by_vision = False           # the filter's place is now the GPS's
                self.counts["reanchored_on_gps"] += 1
                self._say(HealthEvent(r.t_arrival, "filter", "dead-reckoning", "gps",
                                               f"GPS disputed by innovations alone for {r.t_arrival - since:.0f} s "
                                               "with nothing else placing the filter: re-anchored on GPS"))
            self.counts["gps_left_out"] += 1
            return False
        if not self._update(position).accepted:
            return False                                 # a refused position: its velocity is suspect too
        self.last_update["gps"] = r.t_valid
        self._gps_fused_arrival = r.t_arrival
        self._placed_by_vision = False
        self._jump = None                              # the receiver agrees with the filter again
        return True

    def _offset_from_filter(self, r: GpsReading) -> tuple[float, float, float]:
        """A fix's offset from the filter at its time (east, north m) and that offset's sigma (m:
        the fix's, scaled as the filter's GPS model is, and the filter's)."""
        state = self.filter.state_at(r.t_valid)
        return (r.east_m - state.east_m, r.north_m - state.north_m,
                math.hypot(r.sigma_m * math.sqrt(self.filter.gps_scale), state.position_sigma_m))

    def _still_the_jump(self, r: GpsReading) -> bool:
        """Whether a disputed fix is still the jump that vision measured in this dispute (of a
        receiver fused up to ``JUMP_WITNESS_S`` before the dispute began, which began before any
        move of the filter onto vision): its offset from the filter (ENU m) within
        ``JUMP_SIGMAS`` combined sigmas of the offsets this receiver had while vision fixes
        confirmed the filter (their mean; their sigma the stated one or their scatter, whichever
        is larger: :class:`~.jump.MeasuredJump`), the newest measured at most
        ``health.reanchor_measured_s`` ago. The dead reckoning then went where the receiver's
        fixes went, jump and all, so the fix disputes nothing vision did not settle: while vision
        is dark (a turn, a gap in the map) the loop does not re-anchor on it, for at most that
        long, and does where the offset changes (the filter, or the receiver, moved away from what
        vision saw), the measurement grows that old, or another dispute begins. Said once per
        dispute."""
        j = self._jump
        if j is None or j.since != self.gps_health.nis_degraded_since or \
                r.t_valid - j.newest_t > self.config.health.reanchor_measured_s:
            return False
        still = j.explains(*self._offset_from_filter(r), JUMP_SIGMAS)
        if still and not j.said:
            j.said = True
            self._say(HealthEvent(r.t_arrival, "filter", "dead-reckoning", "gps jump known",
                                  f"GPS still {j.magnitude_m:.0f} m from the filter as when vision last confirmed "
                                  f"it ({r.t_valid - j.newest_t:.0f} s ago): not re-anchored on it"))
        if still:
            self.counts["reanchor_withheld_jump"] += 1
        return still

    def _learned_gps_scale(self, r: GpsReading) -> None:
        """The monitor's scale, learned from this fix, into the filter's GPS model for the next one;
        kept for the report, and said once where it passes ``GPS_SCALE_REPORT``."""
        scale = self.gps_health.nis_scale
        seen = self.gps_scale_seen
        if self.filter.gps_scale > 1.0 and self._gps_last_scaled is not None:
            seen["seconds_scaled"] += min(max(r.t_valid - self._gps_last_scaled, 0.0), self.config.health.timeout_s)
        self._gps_last_scaled = r.t_valid
        self.filter.gps_scale = scale
        seen["max"] = max(seen["max"], scale)
        window = self.config.health.nis_adapt_tau_s
        if scale > GPS_SCALE_REPORT and seen["reported_at"] is None and self.gps_health.nis_seen_s >= window:
            # a whole window learned: a street's multipath that the tests let through, or a short drive's
            # first minutes, can move the scale for a while without the preset being wrong
            seen["reported_at"] = r.t_arrival
            self._say(HealthEvent(r.t_arrival, "filter", "gps preset", "gps scaled",
                                           f"over the last {window:.0f} s of trusted fixes the receiver scattered "
                                           f"{math.sqrt(scale):.1f} times as widely as the {self.config.gps.receiver} "
                                           f"preset says: its variance in the filter x{scale:.1f} (where this holds "
                                           "in open sky, a preset that fits the receiver does better; "
                                           "docs/profiles.md)"))

    def _gps_scaled(self, m: Measurement) -> Measurement:
        """A GPS position with its noise times the filter's learned ``gps_scale`` (the monitor's
        ``health.nis_adapt_tau_s``; 1 where that is off)."""
        scale = self.filter.gps_scale
        return m if scale == 1.0 else replace(m, r=m.r * scale)

    def _measured_s(self, t0: float, t1: float) -> float:
        """Seconds of ``[t0, t1]`` that fused odometry steps cover (overlaps counted once)."""
        total, end = 0.0, t0
        for a, b in self._odometry_spans:
            a, b = max(a, end), min(b, t1)
            if b > a:
                total += b - a
                end = b
        return total

    def _dispute_weight_s(self, since: float, now: float) -> float:
        """How long the filter's dead reckoning alone has referee'd a GPS dispute begun at ``since``
        (s), in seconds of unmeasured motion, counted from the dispute's start or the newest vision
        fix the filter took, whichever is later (a vision fix that agrees with the filter is a
        referee of its own): a second that visual odometry measured counts
        ``health.reanchor_s / health.reanchor_measured_s`` of one (a filter whose speed is measured
        drifts that much slower), any other second in full. So the loop re-anchors on disputed GPS
        after ``reanchor_s`` of dead reckoning on the compass and the motion model, after
        ``reanchor_measured_s`` where odometry measured it all along, and in between where
        odometry's run broke (a turn, a frame pair without a step) partway. Measured motion is only
        as good as the place it started from: with an anchor in doubt (:meth:`_anchor_trusted`)
        every second counts in full."""
        start = max(since, self.last_update.get("vision", -math.inf))
        elapsed = max(now - start, 0.0)
        if not self._anchor_trusted(since):
            return elapsed
        h = self.config.health
        measured = min(self._measured_s(start, now), elapsed)
        return elapsed - measured * (1.0 - h.reanchor_s / max(h.reanchor_measured_s, h.reanchor_s))

    def _anchor_trusted(self, since: float) -> bool:
        """Whether the filter's dead reckoning may referee GPS disputed since ``since`` (s) for the
        longer ``health.reanchor_measured_s``: measured motion is only as good as the place it
        started from. An anchor from a re-anchor on disputed GPS is in doubt until vision
        confirms it, or until it held that long before this dispute began."""
        return self._reanchored_at is None or \
            since - self._reanchored_at >= self.config.health.reanchor_measured_s

    # -- compass ------------------------------------------------------------------------------
    def _on_compass(self, ev: CompassEvent) -> None:
        s = ev.sample
        c = self.config.compass
        if not (math.isfinite(s.t) and math.isfinite(s.magnetic_deg)) or \
                (s.field_ut is not None and not math.isfinite(s.field_ut)):
            self.counts["compass_refused_not_finite"] += 1
            return
        s = self._tilt_compensated(s)
        self.compass_health.reading(s.t, s.magnetic_deg, s.field_ut)
        if s.field_ut is not None:
            self.compass_health.field(s.t, s.field_ut)
        self._probe_motors(s)
        s = self._learned(s)
        self._compass_magnetic = s.magnetic_deg
        if self.compass_health.trusted:
            self.last_compass_true = (s.t, self.compass.true_deg(s.magnetic_deg))
        m = self.compass.add(s)
        if m is None or not self.initialised:
            self._log_transitions()
            return
        heading = math.degrees(m.z[0])
        state = self.filter.state_at(s.t)
        self._speed_mps = state.speed_mps
        self.tilt.motion(s.t, state.speed_mps, state.yaw_rate_dps)
        # the compass is judged against the filter only while another sensor that measures the
        # heading (GPS course while moving, vision) has confirmed the filter's lately; a GPS
        # position does not (a filter turning away from the compass keeps taking positions)
        confirmed = any(s.t - self.last_update.get(k, -1e9) <= CONTRIBUTION_WINDOW_S for k in ("gps_course", "vision"))
        if self.heading_known and confirmed and \
                self.filter.state_at(s.t).heading_sigma_deg < 3.0 * c.heading_sigma_deg:
            self.compass_health.gate(s.t, not self.filter.test(m).accepted)
        self._log_transitions()
        if not self.compass_health.trusted:
            self.counts["compass_left_out"] += 1
            return
        if not self.heading_known:
            self.filter.reset_heading(s.t, heading, c.heading_sigma_deg, "first compass heading", from_compass=True)
            self.heading_known = True
            return
        if self._update(m).accepted:
            self.last_update["compass"] = s.t
            self._compass_refused = 0
            return
        # a normal field, nothing else confirming the filter's heading, and the compass refused
        # again and again: the filter lost the heading (a fast turn it did not follow)
        self._compass_refused += 1
        if self._compass_refused >= COMPASS_REFUSALS_TO_RESET and not confirmed:
            self.filter.reset_heading(s.t, heading, c.heading_sigma_deg, f"compass refused {COMPASS_REFUSALS_TO_RESET} times, unconfirmed",
                                      from_compass=True)
            self.counts["heading_resets"] += 1
            self._compass_refused = 0

    def _on_accel(self, ev: AccelEvent) -> None:
        before = self.tilt.refused
        self.tilt.add(ev.t, ev.mps2)
        if self.tilt.refused > before:
            self.counts["accel_refused_not_finite"] += 1

    def _tilt_compensated(self, s: CompassSample) -> CompassSample:
        """The reading's heading in the plane the accelerometer says is level, where a fresh one is
        fitted (:mod:`edge.compass.tilt`); else as it came (the level assumption, its tilt budget)."""
        if s.field_robot is None:
            return s
        up = self.tilt.up_at(s.t)
        if up is None:
            return s
        self.counts["compass_tilt_compensated"] += 1
        return replace(s, magnetic_deg=float(magnetic_heading_deg(s.field_robot, up)), tilt_compensated=True)

    def _probe_motors(self, s: CompassSample) -> None:
        """The raw reading and the speed to the stop probe (a normal field only); a motor field it
        finds is reported once (with the learned one's report, whichever comes first)."""
        if not self.initialised or not self.compass_health.trusted:
            return
        if self.motor_probe.feed(s.t, s.magnetic_deg, self._speed_mps) and not self._motor_reported \
                and self.motor_probe.found(MOTOR_REPORT_DEG):
            self._motor_reported = True
            p = self.motor_probe
            self._say(HealthEvent(s.t, "compass", "ok", "motor field",
                                           f"a field that follows the speed (motors): {p.motor_deg_at_full_speed():.1f} "
                                           f"+- {p.sigma_deg_at_full_speed():.1f} deg at 1.5 m/s, seen at {len(p.k)} "
                                           "stops (the heading shifts as the motors stop and start)"))

    def _learned(self, s: CompassSample) -> CompassSample:
        """The raw reading kept for learning; the reading with the learned error taken off."""
        if self.learning is None:
            return s
        self._compass_raw.append((s.t, s.magnetic_deg))
        if not self.learning.ready:
            return s
        speed = self.filter.state_at(s.t).speed_mps if self.initialised else 0.0
        correction = self.learning.correction_deg(self.compass.true_deg(s.magnetic_deg), speed)
        if correction:
            self.counts["compass_corrected"] += 1
            return replace(s, magnetic_deg=(s.magnetic_deg - correction) % 360.0)
        return s

    def _learn(self, r: GpsReading) -> None:
        """A moving epoch on good GPS, the compass's field normal: its course against the raw compass."""
        if self.learning is None or not r.moving or r.fix.course_deg is None or self.gps_health.state != "ok" \
                or self.compass_health.state != "ok" or not self.initialised:
            return
        near = [m for t, m in self._compass_raw if abs(t - r.t_valid) <= 0.1]
        if not near:
            return
        magnetic = float(circular_mean_deg(np.array(near)))
        state = self.filter.state_at(max(r.t_valid, self.filter.t))
        learned = self.learning.learn(r.t_valid, self.compass.true_deg(magnetic), float(r.fix.course_deg),
                                      float(r.fix.speed_mps or 0.0), math.degrees(float(state.x[YAW_RATE])))
        self.counts["compass_learned"] += learned
        motor = self.learning.motor_deg_at_full_speed()
        if learned and not self._motor_reported and self.learning.motor_field_found(MOTOR_REPORT_DEG):
            self._motor_reported = True
            self._say(HealthEvent(r.t_arrival, "compass", "ok", "corrected",
                                           f"a field that follows the speed (motors): {motor:.1f} deg at 1.5 m/s, "
                                           "learned against GPS course and taken off each reading"))

    def _learn_from_vision(self, t: float, heading_deg: float, sigma_deg: float) -> None:
        """A verified vision fix the filter took, sure of its heading: its heading against the raw
        compass at the frame's time (``compass.learn_from_vision``)."""
        c = self.config.compass
        if self.learning is None or not c.learn_from_vision or sigma_deg > c.learn_vision_sigma_deg \
                or self.compass_health.state != "ok":
            return
        near = [m for tc, m in self._compass_raw if abs(tc - t) <= 0.1]
        if not near:
            return
        state = self.filter.state_at(max(t, self.filter.t))
        learned = self.learning.learn(t, self.compass.true_deg(float(circular_mean_deg(np.array(near)))),
                                      heading_deg, state.speed_mps, math.degrees(float(state.x[YAW_RATE])),
                                      any_speed=True)
        self.counts["compass_learned_from_vision"] += learned

    # -- camera and vision ----------------------------------------------------------------------
    def _on_frame(self, ev: FrameEvent) -> None:
        """A frame the driver took (the image is not looked at here): the camera is alive."""
        self.camera.frame(ev.t, reported=True)

    def _on_odometry(self, ev: OdometryEvent) -> None:
        """A frame pair's speed: into the filter once it is placed (it measures motion, not where)."""
        self.counts["odometry_steps"] += 1
        if not self.initialised:
            self.counts["odometry_before_fix"] += 1
            return
        if self._update(self.odometry.measurement(ev.step, ev.t)).accepted:
            self._odometry_spans.append((ev.step.t0, ev.step.t1))
            self.last_update["odometry"] = ev.step.t1

    def _on_vision(self, ev: VisionEvent) -> None:
        result = ev.result
        self.camera.frame(result.t_frame, reported=False)
        for sink in self.sinks:
            sink.vision(result)
        v = self.config.vision
        estimate = next((result.estimates[m] for m in v.fuse_order if m in result.estimates), None)
        if estimate is None:
            return
        self.counts["vision_fixes"] += 1
        if not self.vision_wanted(result.t_frame):
            self.counts["vision_refused_off_map"] += 1
            return
        if self.plane.moved:                     # the estimate is in the map's plane: bring it to the loop's
            e, n = self.plane.from_home(estimate.east_m, estimate.north_m)
            estimate = replace(estimate, east_m=float(e), north_m=float(n))
        need = v.min_support if self.initialised else max(v.min_support, v.init_min_support)
        if estimate.support < need:
            self.counts["vision_refused_weak_evidence"] += 1
            if not self.initialised and estimate.support >= v.min_support:
                vf = self.vision.fix(estimate, result.t_frame, ev.t, None)
                m = vf.measurement
                if m is not None and vf.verified and self._on_footprint(float(m.z[0]), float(m.z[1])):
                    self._weak_first = m         # for the first GPS fix to place (Loop._position)
            return
        sigma_now = self.filter.state_at(ev.t).position_sigma_m if self.initialised else None
        vf = self.vision.fix(estimate, result.t_frame, ev.t, sigma_now)
        if vf.measurement is None:
            self.counts[f"vision_{vf.reason.replace(' ', '_').replace(',', '')}"] += 1
            return
        m = vf.measurement
        e, n, h, sigma, sigma_h = _fix_terms(m)
        if not self._on_footprint(e, n):
            self.counts["vision_refused_fix_off_map"] += 1     # a solve extrapolated past the survey
            return
        if not self.initialised:
            compass = self.last_compass_true
            use = compass is not None and result.t_frame - compass[0] < COMPASS_RECENT_S
            if use:
                h, sigma_h = compass[1], self.config.compass.heading_sigma_deg       # the compass knows better
            self.filter.initialise(result.t_frame, e, n, sigma, h, sigma_h, reason="first vision fix",
                                   from_compass=use)
            self.heading_known = True
            self._placed_by_vision = True
            self._vision_placed_at = ev.t
            self._placed_against_gps = False
            self.counts["initialised_by_vision"] += 1
            return
        res = self._update(m)
        if res.accepted:
            self._vision_taken(m, vf.verified)
            return
        if res.reason == "too late" or not vf.verified or self.gps_health.trusted:
            return
        onto = self.resets.refuse(RefusedFix(result.t_frame, e, n, sigma, h, sigma_h))
        if onto is not None:
            self.filter.initialise(onto.t, onto.east_m, onto.north_m, onto.sigma_m, onto.heading_deg,
                                   onto.sigma_heading_deg, reason="consistent vision fixes refused", keep_motion=True)
            self._placed_by_vision = True
            self._vision_placed_at = ev.t
            # vision beat the receiver that was then placing the robot: a fix of that receiver off
            # the map (a hidden multipath jump past the street) is judged by its innovations as any
            # other, not taken as proof that the map was wrong
            g = self._gps_last
            self._placed_against_gps = g is not None and onto.t - g[0] <= GPS_PLACES_S
            self._reanchored_at = None
            self._jump = None                          # measured from the place the filter left
            self.counts["vision_resets"] += 1
            self._say(HealthEvent(ev.t, "filter", "lost", "vision",
                                           f"{self.config.vision.reset_after} consistent vision fixes refused: "
                                           "moved onto vision"))

    def _vision_taken(self, m: Measurement, verified: bool, learn: bool = True) -> None:
        """A vision fix the filter took (``m``, valid at its frame's time): vision feeds the fix,
        referees GPS against it (``_vision_last``), confirms the filter's anchor and knows its
        heading; a verified fix also ends a run of refused ones and, sure of its heading, teaches
        the compass (``compass.learn_from_vision``; ``learn=False``: not, where the filter's speed
        and turn rate are not known yet)."""
        t = m.t_valid
        e, n, h, sigma, sigma_h = _fix_terms(m)
        if verified:
            self.resets.clear()
            if learn:
                self._learn_from_vision(t, h, sigma_h)
        self.last_update["vision"] = t
        self._vision_last = (t, e, n, sigma)
        self._reanchored_at = None                       # vision agrees with the filter: its anchor is confirmed
        self.heading_known = True

    # -- the map --------------------------------------------------------------------------------
    def _on_footprint(self, east_m: float, north_m: float) -> bool:
        """Whether a point of the loop's plane (ENU m) lies in the map's footprint (held in the
        map's plane); True without a footprint."""
        if self.footprint is None:
            return True
        e, n = self.plane.to_home(east_m, north_m)
        return bool(self.footprint.contains(float(e), float(n)))

    def _off_map(self, east_m: float, north_m: float, sigma_m: float) -> bool:
        if self.footprint is None:
            return False
        e, n = self.plane.to_home(east_m, north_m)
        return self.footprint.distance_m(e, n) > OFF_MAP_SIGMAS * max(sigma_m, 1.0)

    def where(self, t: float) -> str:
        """``on`` or ``off`` the map's footprint, as the newest GPS fix (within ``GPS_PLACES_S``)
        and the filter place the robot (off where either places it off), or ``unknown``. A fix
        the filter disputes on its innovations alone (a hidden multipath jump) does not say where
        the robot is while the filter's own place came from GPS it trusted, or from vision fixes
        that beat this receiver: the loop does not fuse that fix, and vision must not sleep
        because of it."""
        if self.footprint is None:
            return "on"
        said = False
        g = self._gps_last
        filter_places = self.initialised and not self._placed_by_vision
        if g is not None and abs(t - g[0]) <= GPS_PLACES_S and \
                not (self._gps_disputed and (filter_places or self._placed_against_gps)):
            said = True
            if self._off_map(g[1], g[2], g[3]):
                return "off"
        if filter_places:
            f = self.filter.state_at(t)
            if math.isfinite(f.position_sigma_m):
                said = True
                if self._off_map(f.east_m, f.north_m, f.position_sigma_m):
                    return "off"
        return "on" if said else "unknown"

    def vision_wanted(self, t: float) -> bool:
        """Whether vision may run on a frame at ``t``: not where the robot is off the map."""
        return self.where(t) != "off"

    # -- out ----------------------------------------------------------------------------------
    def state(self, t: float) -> FusedState:
        """The fix at ``t``: the filter's prediction, the monitors' states, and which sensors fed
        it over the last ``CONTRIBUTION_WINDOW_S``."""
        self.gps_health.tick(t)
        self.compass_health.tick(t)
        self.camera.tick(t, lambda: self.vision_wanted(t))
        self._log_transitions()
        recent = {k for k, tu in self.last_update.items() if t - tu <= CONTRIBUTION_WINDOW_S}
        mode = mode_of(recent, self.initialised)
        if not self.initialised:
            nan = float("nan")
            return FusedState(t, nan, nan, nan, np.full((2, 2), nan), nan, nan, self.gps_health.state,
                              self.compass_health.state, mode, False, self.camera.state)
        f = self.filter.state_at(t)
        return FusedState(t, f.east_m, f.north_m, f.heading_deg, f.position_cov, f.heading_sigma_deg,
                          f.speed_mps, self.gps_health.state, self.compass_health.state, mode, True,
                          self.camera.state, max(self.filter.counts["position_resets"] - 1, 0))

    def publish(self, t: float, status: dict | None = None) -> FusedState:
        """One output epoch: the fix at ``t`` and the health events since the last, to every sink."""
        s = self.state(t)
        new, self._unpublished = self._unpublished, []
        for sink in self.sinks:
            sink.fused(s, new, status or {})
        return s

    def prior(self, t: float) -> Prior | None:
        """The filter's estimate for vision (the place shortlist, the landmark association), moved
        out to the camera by its lever arm, in the map's plane, while it knows where it is within
        ``PRIOR_MAX_SIGMA_M``; its sigma never below ``vision.prior_sigma_floor_m``, so that the
        shortlist does not follow the filter's drift."""
        if not self.initialised:
            return None
        f = self.filter.state_at(t)
        if f.position_sigma_m > PRIOR_MAX_SIGMA_M:
            return None
        e, n = self.plane.to_home(*self.arm.camera_from_robot(f.east_m, f.north_m, f.heading_deg))
        return Prior(float(e), float(n), max(f.position_sigma_m, self.config.vision.prior_sigma_floor_m),
                     f.heading_deg, max(f.heading_sigma_deg, 2.0))

    def nis_report(self) -> dict:
        """Per sensor: updates tested, mean NIS against its degrees of freedom, the fraction
        inside the gate."""
        out = {}
        for sensor, rows in sorted(self.nis.items()):
            v = np.array([r.nis for r in rows])
            out[sensor] = {"n": len(rows), "dof": rows[0].dof, "mean_nis": float(v.mean()),
                           "median_nis": float(np.median(v)),
                           "inside_gate": float(np.mean([r.accepted for r in rows])),
                           "gate_probability": getattr(self.config.filter, f"gate_{sensor}")}
        return out
