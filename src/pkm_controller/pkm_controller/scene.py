"""The 3D scene of the machine as plain marker descriptions (numpy/stdlib only, no ROS).

`SceneModel.update(now_s, joints, pose, margin)` takes the measured joints (rho1, rho2, rho3) (m),
the measured tool pose (x, y, beta) (m, m, rad) and the measured combined margin (dimensionless)
and records the path travelled; `markers()` gives the machine as `MarkerSpec`s in frame pkm_base
(metres): the base frame, the useful-workspace square (`Workspace.corners()`), the three actuator
rails over their travel, the sliders, the two PPa legs (each drawn as its parallelogram), the PUU
leg (A3 B3 and the tool body B3 P), the tool axis j through P, the tool's z axis turned by beta,
the tool centre point coloured by the margin band, and a label; `path_marker()` the path travelled,
each point coloured by its margin band. Every point of a leg comes from `kinematics.leg_points`
(the spec's placement); nothing here re-derives the kinematics.

Margin bands (`margin_band`, the machine's `Thresholds`, as the watchdog applies them): INSIDE
(green) above decelerate_threshold, DECELERATE (amber) below it, HALT (red) at or below
halt_threshold, UNKNOWN (grey) without a finite margin.

`conversions.scene_marker_array_cdr` turns MarkerSpecs into the CDR of a
visualization_msgs/MarkerArray; the kinds are that message's type codes (MarkerKind).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum, StrEnum

from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import Geometry, Point3, Thresholds, Vec3, guide_foot, leg_points

Rgba = tuple[float, float, float, float]
"""A colour: red, green, blue, alpha in [0, 1]."""


class MarkerKind(IntEnum):
    """Marker shapes; the values are visualization_msgs/Marker's type constants."""

    ARROW = 0
    SPHERE = 2
    LINE_STRIP = 4
    LINE_LIST = 5
    CUBE_LIST = 6
    SPHERE_LIST = 7
    TEXT_VIEW_FACING = 9


class MarginBand(StrEnum):
    """Where a combined margin lies with respect to the machine's thresholds."""

    INSIDE = "inside"
    DECELERATE = "decelerate"
    HALT = "halt"
    UNKNOWN = "unknown"


BAND_COLOURS: dict[MarginBand, Rgba] = {
    MarginBand.INSIDE: (0.10, 0.75, 0.25, 1.0),      # green
    MarginBand.DECELERATE: (1.00, 0.70, 0.00, 1.0),  # amber
    MarginBand.HALT: (0.90, 0.10, 0.10, 1.0),        # red
    MarginBand.UNKNOWN: (0.55, 0.55, 0.55, 1.0),     # grey
}

AXIS_COLOURS: tuple[Rgba, Rgba, Rgba] = ((0.9, 0.15, 0.15, 1.0), (0.15, 0.8, 0.15, 1.0),
                                         (0.2, 0.35, 0.95, 1.0))
"""x = e1 red, y = e2 green, z = e3 blue (the RViz/Foxglove convention)."""
PPA_COLOUR: Rgba = (0.45, 0.6, 0.8, 1.0)
PUU_COLOUR: Rgba = (0.85, 0.55, 0.25, 1.0)
TOOL_COLOUR: Rgba = (0.8, 0.2, 0.8, 1.0)
AXIS_J_COLOUR: Rgba = (0.1, 0.8, 0.85, 1.0)
RAIL_COLOUR: Rgba = (0.6, 0.6, 0.6, 0.6)
WORKSPACE_COLOUR: Rgba = (0.9, 0.9, 0.9, 0.8)
LABEL_COLOUR: Rgba = (1.0, 1.0, 1.0, 1.0)

# Namespaces of the markers (one place: the node, the tests and the README name them).
NS_BASE_FRAME = "base_frame"
NS_WORKSPACE = "workspace"
NS_RAILS = "rails"
NS_SLIDERS = "sliders"
NS_PPA_LEGS = "ppa_legs"
NS_PUU_LEG = "puu_leg"
NS_JOINTS = "joints"
NS_AXIS_J = "tool_axis_j"
NS_TOOL = "tool"
NS_TCP = "tcp"
NS_LABEL = "label"
NS_PATH = "path"

RAIL_LENGTH_WITHOUT_LIMITS_M = 1.0
"""Drawn length (m) of an actuator rail around its slider when the machine has no joint limits."""


def margin_band(margin: float | None, thresholds: Thresholds) -> MarginBand:
    """The band of a combined margin (dimensionless): HALT at or below halt_threshold, DECELERATE
    below decelerate_threshold, INSIDE otherwise; UNKNOWN when None or not finite (-inf, the
    margin of an unreachable pose, is HALT)."""
    if margin is None or math.isnan(margin) or margin == math.inf:
        return MarginBand.UNKNOWN
    if margin <= thresholds.halt_threshold:
        return MarginBand.HALT
    if margin < thresholds.decelerate_threshold:
        return MarginBand.DECELERATE
    return MarginBand.INSIDE


@dataclass(frozen=True, slots=True)
class MarkerSpec:
    """One marker in pkm_base. points (m): the vertices of a line, list or arrow (an ARROW is
    two points, tail and head); colors: one per point, or () for the one `color`; scale (m):
    line width (lines), size (sphere/cube lists, spheres), shaft diameter, head diameter, head
    length (arrows), text height (text, in scale[2]); position (m): where a sphere or text is."""

    namespace: str
    marker_id: int
    kind: MarkerKind
    color: Rgba
    scale: Point3
    points: tuple[Point3, ...] = ()
    colors: tuple[Rgba, ...] = ()
    position: Point3 = (0.0, 0.0, 0.0)
    text: str = ""


@dataclass(frozen=True, slots=True)
class SceneConfig:
    """Drawing sizes (m) and the path history. path_max_points: points kept (the oldest go
    first); path_min_spacing_m: a new point is kept when it is this far (x-y) from the last kept
    one, or when its margin band differs from the last kept one's (so the colour changes where the
    band did)."""

    path_max_points: int = 1000
    path_min_spacing_m: float = 0.005
    line_width_m: float = 0.012
    parallelogram_width_m: float = 0.08
    joint_diameter_m: float = 0.04
    slider_size_m: float = 0.07
    frame_axis_length_m: float = 0.25
    axis_j_half_length_m: float = 0.25
    tool_length_m: float = 0.2
    path_width_m: float = 0.008
    label_height_m: float = 0.05

    def __post_init__(self) -> None:
        if isinstance(self.path_max_points, bool) or not isinstance(self.path_max_points, int) \
                or self.path_max_points < 2:
            raise ConfigError(f"SceneConfig.path_max_points = {self.path_max_points!r}: "
                              "must be an integer >= 2")
        for name in ("path_min_spacing_m", "line_width_m", "parallelogram_width_m", "joint_diameter_m",
                     "slider_size_m", "frame_axis_length_m", "axis_j_half_length_m", "tool_length_m",
                     "path_width_m", "label_height_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"SceneConfig.{name} = {value!r}: must be a finite number > 0")


class PathHistory:
    """The tool centre point's path in the plane z = 0: a bounded, decimated list of (x, y) (m)
    with the margin band at each point."""

    def __init__(self, max_points: int, min_spacing_m: float) -> None:
        self._points: deque[tuple[float, float, MarginBand]] = deque(maxlen=max_points)
        self._min_spacing2 = min_spacing_m * min_spacing_m
        self.version = 0
        """Counts the points kept so far: a viewer's copy is current while this is unchanged."""

    def add(self, x: float, y: float, band: MarginBand) -> bool:
        """Keep (x, y) (m) when it is far enough from the last kept point or changes the band;
        True when kept. Non-finite points are not kept."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return False
        if self._points:
            last_x, last_y, last_band = self._points[-1]
            if band == last_band and (x - last_x) ** 2 + (y - last_y) ** 2 < self._min_spacing2:
                return False
        self._points.append((x, y, band))
        self.version += 1
        return True

    def clear(self) -> None:
        self._points.clear()
        self.version += 1

    def __len__(self) -> int:
        return len(self._points)

    def points(self) -> tuple[tuple[float, float, MarginBand], ...]:
        return tuple(self._points)


def _add(a: Point3, b: Point3, scale: float = 1.0) -> Point3:
    return (a[0] + scale * b[0], a[1] + scale * b[1], a[2] + scale * b[2])


class SceneModel:
    """The machine's scene from its measured state. Units: m, rad; margins dimensionless."""

    def __init__(self, geometry: Geometry, config: SceneConfig | None = None) -> None:
        self.geometry = geometry
        self.config = config or SceneConfig()
        self.path = PathHistory(self.config.path_max_points, self.config.path_min_spacing_m)
        self.joints: Vec3 | None = None
        self.pose: Vec3 | None = None
        self.margin: float | None = None
        self.band = MarginBand.UNKNOWN
        self.updated_s: float | None = None
        self._static = self._static_markers()

    def update(self, now_s: float, joints: Vec3 | None, pose: Vec3 | None,
               margin: float | None) -> MarginBand:
        """Take the newest measured joints (m), tool pose (m, m, rad) and combined margin (None:
        none received yet, keep the previous one) at time now_s (s); record the path point.
        Returns the margin band of the tool centre point."""
        if joints is not None:
            self.joints = joints
        if pose is not None:
            self.pose = pose
        if margin is not None:
            self.margin = margin
        self.band = margin_band(self.margin, self.geometry.thresholds)
        self.updated_s = now_s
        if self.pose is not None:
            self.path.add(self.pose[0], self.pose[1], self.band)
        return self.band

    # --- markers ------------------------------------------------------------------------------

    def markers(self) -> tuple[MarkerSpec, ...]:
        """The whole machine (without the path): the fixed parts, then, once joints and a pose
        have been received, the legs and the tool, and the label."""
        moving = self._moving_markers() if self.joints is not None and self.pose is not None else ()
        return self._static + moving + (self._label(),)

    def path_marker(self) -> MarkerSpec:
        """The path travelled (LINE_STRIP at z = 0), one colour per point by its margin band; no
        points until there are two (a line strip needs two)."""
        points = self.path.points() if len(self.path) >= 2 else ()
        return MarkerSpec(NS_PATH, 0, MarkerKind.LINE_STRIP, BAND_COLOURS[MarginBand.UNKNOWN],
                          (self.config.path_width_m, 0.0, 0.0),
                          points=tuple((x, y, 0.0) for x, y, _ in points),
                          colors=tuple(BAND_COLOURS[band] for _, _, band in points))

    def _static_markers(self) -> tuple[MarkerSpec, ...]:
        g, c = self.geometry, self.config
        shaft = (0.02, 0.04, 0.05)
        origin = (0.0, 0.0, 0.0)
        units: tuple[Point3, Point3, Point3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        frame = tuple(MarkerSpec(NS_BASE_FRAME, i, MarkerKind.ARROW, AXIS_COLOURS[i], shaft,
                                 points=(origin, _add(origin, units[i], c.frame_axis_length_m)))
                      for i in range(3))
        out: list[MarkerSpec] = list(frame)
        if g.workspace is not None:
            corners = tuple((u, v, 0.0) for u, v in g.workspace.corners())
            out.append(MarkerSpec(NS_WORKSPACE, 0, MarkerKind.LINE_STRIP, WORKSPACE_COLOUR,
                                  (c.line_width_m * 0.5, 0.0, 0.0), points=corners + corners[:1]))
        return tuple(out)

    def rails(self) -> tuple[tuple[Point3, Point3], tuple[Point3, Point3], tuple[Point3, Point3]]:
        """The three actuator rails (m): each from the slider's position at the lower to the upper
        end of its travel (or RAIL_LENGTH_WITHOUT_LIMITS_M around the current slider)."""
        g = self.geometry
        joints = self.joints or (-g.L, -g.L, -g.L2)
        if g.joint_limits is not None:
            travel = tuple((axis.lower, axis.upper) for axis in g.joint_limits.axes)
        else:
            half = 0.5 * RAIL_LENGTH_WITHOUT_LIMITS_M
            travel = tuple((q - half, q + half) for q in joints)
        foot = guide_foot(g)
        (l1, u1), (l2, u2), (l3, u3) = travel
        return (((l1, 0.0, 0.0), (u1, 0.0, 0.0)), ((0.0, l2, 0.0), (0.0, u2, 0.0)),
                ((foot[0], foot[1], l3), (foot[0], foot[1], u3)))

    def _moving_markers(self) -> tuple[MarkerSpec, ...]:
        assert self.joints is not None and self.pose is not None
        g, c = self.geometry, self.config
        legs = leg_points(g, self.joints, self.pose)
        width = c.line_width_m
        rails = self.rails()
        rail_points = tuple(p for rail in rails for p in rail)
        half = 0.5 * c.parallelogram_width_m
        up = (0.0, 0.0, 1.0)
        out = [
            MarkerSpec(NS_RAILS, 0, MarkerKind.LINE_LIST, RAIL_COLOUR, (width * 0.5, 0.0, 0.0),
                       points=rail_points),
            MarkerSpec(NS_SLIDERS, 0, MarkerKind.CUBE_LIST, PPA_COLOUR, (c.slider_size_m,) * 3,
                       points=(legs.a1, legs.a2, legs.a3),
                       colors=(PPA_COLOUR, PPA_COLOUR, PUU_COLOUR)),
        ]
        # A PPa leg: the parallelogram A_i -> P, its two bars offset by +-half along z (normal to
        # the plane of motion, so that the platform keeps its orientation), closed at both ends.
        for leg_id, slider in ((1, legs.a1), (2, legs.a2)):
            top_a, bottom_a = _add(slider, up, half), _add(slider, up, -half)
            top_p, bottom_p = _add(legs.p, up, half), _add(legs.p, up, -half)
            bars = (top_a, top_p, bottom_a, bottom_p, top_a, bottom_a, top_p, bottom_p)
            out.append(MarkerSpec(NS_PPA_LEGS, leg_id, MarkerKind.LINE_LIST, PPA_COLOUR, (width, 0.0, 0.0),
                                  points=bars))
        out.append(MarkerSpec(NS_PUU_LEG, 3, MarkerKind.LINE_LIST, PUU_COLOUR, (width, 0.0, 0.0),
                              points=(legs.a3, legs.b3, legs.b3, legs.p)))
        out.append(MarkerSpec(NS_JOINTS, 0, MarkerKind.SPHERE_LIST, PUU_COLOUR, (c.joint_diameter_m,) * 3,
                              points=(legs.a3, legs.b3)))
        j_half = c.axis_j_half_length_m
        out.append(MarkerSpec(NS_AXIS_J, 0, MarkerKind.LINE_LIST, AXIS_J_COLOUR, (width * 0.5, 0.0, 0.0),
                              points=(_add(legs.p, legs.axis_j, -j_half), _add(legs.p, legs.axis_j, j_half))))
        out.append(MarkerSpec(NS_TOOL, 0, MarkerKind.ARROW, TOOL_COLOUR, (0.02, 0.04, 0.05),
                              points=(legs.p, _add(legs.p, legs.tool_z, c.tool_length_m))))
        out.append(MarkerSpec(NS_TCP, 0, MarkerKind.SPHERE, BAND_COLOURS[self.band],
                              (c.joint_diameter_m * 1.5,) * 3, position=legs.p))
        return tuple(out)

    def _label(self) -> MarkerSpec:
        c = self.config
        if self.joints is None or self.pose is None:
            text, where = "waiting for /joint_states and /pkm/tool_pose", (0.0, 0.0, 0.3)
        else:
            x, y, beta = self.pose
            margin = "n/a" if self.margin is None else f"{self.margin:.3f}"
            text = f"beta {math.degrees(beta):.1f} deg, margin {margin} ({self.band.value})"
            where = (x, y, 0.3)
        return MarkerSpec(NS_LABEL, 0, MarkerKind.TEXT_VIEW_FACING, LABEL_COLOUR,
                          (0.0, 0.0, c.label_height_m), position=where, text=text)


__all__ = ["AXIS_COLOURS", "BAND_COLOURS", "MarginBand", "MarkerKind", "MarkerSpec", "PathHistory", "Rgba",
           "SceneConfig", "SceneModel", "margin_band"]
