"""The singularity watchdog's decisions, ROS-free: margins of every sample it is given.

Two sources are watched, each with its own safety.HysteresisMonitor (MoveIt Servo's three
thresholds with hysteresis) and safety.StaleInputMonitor:
- "commanded": the controller's reference pose (and goal) of every control period;
- "measured": the plant's measured joints of every sample, through direct kinematics.
Every sample gives one `MarginReport` (the node publishes each as SingularityMargins). When the
measured input is stale, the commanded verdict is a halt too: it is the one the controller obeys.
`stale_reports` gives the STALE_INPUT reports of silent inputs (the node calls it periodically).

Approaching or leaving: the margin is also evaluated at a look-ahead pose, lookahead_s ahead at the
sample's velocity (from consecutive header stamps), or a small step toward the goal when at rest.
Times: ns on the stamps' clock. Units: m, rad; margins dimensionless.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from pkm_controller.kinematics import Geometry, LastCall, Margins, Status, Vec3, direct_kinematics, margins
from pkm_controller.safety import (
    HysteresisMonitor,
    StaleInputMonitor,
    WatchdogConfig,
    WatchdogStatus,
    combined_margin,
)

COMMANDED = "commanded"
MEASURED = "measured"
_MAX_VELOCITY_GAP_S = 0.1
"""Consecutive samples further apart than this (s) give no velocity (a pause, not a motion)."""
_MIN_LOOKAHEAD_STEP = 1e-3
"""Step toward the goal (m or rad) that tells approaching from leaving when at rest."""


@dataclass(frozen=True, slots=True)
class MarginReport:
    """The watchdog's verdict on one sample of one source (see SingularityMargins.msg)."""

    source: str
    stamp_ns: int
    pose: Vec3 | None
    margins: Margins | None
    margin: float
    binding: str
    status: WatchdogStatus
    velocity_scale: float
    reason: str


def lookahead_pose(reference: Vec3, velocity: Vec3, goal: Vec3 | None, horizon_s: float,
                   min_step: float = _MIN_LOOKAHEAD_STEP) -> Vec3:
    """The pose the reference moves to next: reference + velocity * horizon (s) when moving, else a
    small step (min_step, m or rad) toward the goal, else the reference itself."""
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    if speed * horizon_s > 1e-9:
        return (reference[0] + velocity[0] * horizon_s, reference[1] + velocity[1] * horizon_s,
                reference[2] + velocity[2] * horizon_s)
    if goal is None:
        return reference
    delta = (goal[0] - reference[0], goal[1] - reference[1], goal[2] - reference[2])
    distance = math.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
    if distance < 1e-9:
        return reference
    f = min(min_step, distance) / distance
    return (reference[0] + delta[0] * f, reference[1] + delta[1] * f, reference[2] + delta[2] * f)


class SourceState:
    """The watchdog's view of one input: last pose, its margins, the status in force."""

    def __init__(self, name: str, config: WatchdogConfig, geometry: Geometry) -> None:
        self.name = name
        # At rest the same pose and look-ahead come every period: each keeps its last margins.
        self.margins_now = LastCall(functools.partial(margins, geometry))
        self.margins_ahead = LastCall(functools.partial(margins, geometry))
        self.monitor = HysteresisMonitor(config)
        self.stale = StaleInputMonitor(config.stale_timeout_s)
        self.pose: Vec3 | None = None
        self.stamp_s = 0.0
        self.margins: Margins | None = None
        self.margin = math.nan
        self.binding = ""
        self.min_margin = math.inf
        self.status = WatchdogStatus.OK
        self.scale = 0.0
        self.reason = "no input yet"
        self.count = 0


class WatchdogCore:
    """Margins and verdicts of the commanded and the measured pose (see the module docstring)."""

    def __init__(self, geometry: Geometry, config: WatchdogConfig, lookahead_s: float = 0.02) -> None:
        self.geometry = geometry
        self.config = config
        self.lookahead_s = lookahead_s
        self.commanded = SourceState(COMMANDED, config, geometry)
        self.measured = SourceState(MEASURED, config, geometry)
        self._measured_fk = LastCall(functools.partial(direct_kinematics, geometry))
        self.events: list[tuple[WatchdogStatus, str]] = []
        """Status changes (new status, "<source>: <STATUS> (<reason>)"), for the log (the caller
        drains it)."""

    def on_commanded(self, now_ns: int, stamp_ns: int, pose: Vec3, goal: Vec3 | None) -> MarginReport:
        """A commanded reference pose (m, m, rad) and its goal, stamped stamp_ns."""
        report = self._evaluate(self.commanded, now_ns, stamp_ns, pose, goal)
        if self.measured.stale.is_stale(now_ns * 1e-9):
            # The commanded margins are the watchdog's verdict for the controller: a stale
            # measured state halts motion through them too.
            why = self._silence(self.measured, now_ns)
            report = self._with_status(report, WatchdogStatus.STALE_INPUT, f"joint_states {why}: halt")
        return self._record(self.commanded, report)

    def on_measured(self, now_ns: int, stamp_ns: int, joints: Vec3 | None) -> MarginReport | None:
        """Measured joints (m) stamped stamp_ns; None (lost feedback) counts as no input: the stale
        check reports it."""
        if joints is None:
            return None
        fk = self._measured_fk(*joints)
        if fk.status != Status.OK or fk.pose is None:
            source = self.measured
            source.stale.feed(now_ns * 1e-9)
            source.count += 1
            report = MarginReport(MEASURED, stamp_ns, source.pose, source.margins, source.margin,
                                  source.binding, WatchdogStatus.INVALID_INPUT, 0.0,
                                  f"direct kinematics failed: {fk.reason}")
            return self._record(source, report)
        return self._record(self.measured, self._evaluate(self.measured, now_ns, stamp_ns, fk.pose, None,
                                                           fk.margins))

    def stale_reports(self, now_ns: int) -> list[MarginReport]:
        """STALE_INPUT reports (velocity scale 0) of each input silent for longer than its timeout."""
        reports = []
        for source, what in ((self.commanded, "controller state"), (self.measured, "joint_states")):
            if source.stale.is_stale(now_ns * 1e-9):
                report = MarginReport(source.name, now_ns, source.pose, source.margins, source.margin,
                                      source.binding, WatchdogStatus.STALE_INPUT, 0.0,
                                      f"{what} {self._silence(source, now_ns)}: halt")
                reports.append(self._record(source, report))
        return reports

    # --- internals -------------------------------------------------------------------------

    @staticmethod
    def _silence(source: SourceState, now_ns: int) -> str:
        age = source.stale.age(now_ns * 1e-9)
        return "never received" if math.isinf(age) else f"silent for {age:.3f} s"

    @staticmethod
    def _with_status(report: MarginReport, status: WatchdogStatus, reason: str) -> MarginReport:
        return MarginReport(report.source, report.stamp_ns, report.pose, report.margins, report.margin,
                            report.binding, status, 0.0, reason)

    def _evaluate(self, source: SourceState, now_ns: int, stamp_ns: int, pose: Vec3,
                  goal: Vec3 | None, pose_margins: Margins | None = None) -> MarginReport:
        """pose_margins: the margins at pose when the caller has them (the direct kinematics of a
        measured sample computes them), else they are computed here."""
        source.stale.feed(now_ns * 1e-9)
        source.count += 1
        # Velocity from consecutive poses gives the look-ahead direction (approaching or leaving).
        # Header stamps, not receipt times: messages that arrive in a burst keep their spacing.
        t = stamp_ns * 1e-9
        velocity: Vec3 = (0.0, 0.0, 0.0)
        previous = source.pose
        if previous is not None and 0.0 < t - source.stamp_s < _MAX_VELOCITY_GAP_S:
            dt = t - source.stamp_s
            velocity = ((pose[0] - previous[0]) / dt, (pose[1] - previous[1]) / dt,
                        (pose[2] - previous[2]) / dt)
        source.pose, source.stamp_s = pose, t
        ahead = lookahead_pose(pose, velocity, goal, self.lookahead_s)
        thresholds = self.geometry.thresholds
        m_now = pose_margins if pose_margins is not None else source.margins_now(*pose)
        margin_now, binding = combined_margin(m_now, thresholds) if m_now is not None else (-math.inf,
                                                                                           "assembly")
        if ahead == pose:
            margin_next = margin_now
        else:
            m_next = source.margins_ahead(*ahead)
            margin_next = combined_margin(m_next, thresholds)[0] if m_next is not None else -math.inf
        decision = source.monitor.update(margin_now, margin_next)
        source.margins, source.margin, source.binding = m_now, margin_now, binding
        source.min_margin = min(source.min_margin, margin_now)
        return MarginReport(source.name, stamp_ns, pose, m_now, margin_now, binding, decision.status,
                            decision.velocity_scale, decision.reason)

    def _record(self, source: SourceState, report: MarginReport) -> MarginReport:
        if report.status != source.status:
            self.events.append((report.status, f"{source.name}: {report.status.name} ({report.reason})"))
        source.status, source.scale, source.reason = report.status, report.velocity_scale, report.reason
        return report
