"""The renderables of `./pkm watch` (rich): the live tables of a MachineClient (controller state,
margins, joint states, /diagnostics) and the aggregated diagnostics tree (/diagnostics_agg).

Units in the tables: m, m/s, N, rad; margins dimensionless. Levels are diagnostic_msgs' (OK, WARN,
ERROR, STALE), coloured green, yellow, red, magenta.
"""

from __future__ import annotations

import math
from typing import Any

from rich.console import Group
from rich.table import Table
from rich.text import Text
from rich.tree import Tree

from pkm_controller.controller_core import ControllerMode
from pkm_controller.conversions import diagnostic_level
from pkm_controller.diagnostic_analyzers import ERROR, OK, STALE, WARN, toplevel_level
from pkm_controller.safety import CommandStatus, WatchdogStatus

_LEVEL_STYLE = {OK: "green", WARN: "yellow", ERROR: "red", STALE: "magenta"}
_LEVEL_NAME = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
_WATCHDOG_LEVEL: dict[int, int] = {
    WatchdogStatus.OK: OK,
    WatchdogStatus.DECELERATE_APPROACHING: WARN,
    WatchdogStatus.DECELERATE_LEAVING: WARN,
    WatchdogStatus.JOINT_BOUND: WARN,
    WatchdogStatus.HALT: ERROR,
    WatchdogStatus.INVALID_INPUT: ERROR,
    WatchdogStatus.STALE_INPUT: STALE,
}
"""The level of a watchdog status, as the watchdog's own diagnostics give it; a code no member
has is ERROR."""


def _controller_level(status: int) -> int:
    """FAULT is an error; any other status but OK (a refusal, a watchdog halt) a warning."""
    if status == CommandStatus.FAULT:
        return ERROR
    return WARN if status != CommandStatus.OK else OK


def aggregated_tree(aggregated: dict[str, Any]) -> Tree:
    """A rich Tree of the /diagnostics_agg statuses (by name, full paths such as
    /PKM/Controller/control loop), each path segment a branch with its level and message; the
    root shows the top-level state (diagnostic_aggregator's rule over every item)."""
    levels = {name: diagnostic_level(status.level) for name, status in aggregated.items()}
    top = toplevel_level(list(levels.values()))
    root = Tree(Text.assemble("/diagnostics_agg  ", (_LEVEL_NAME[top], _LEVEL_STYLE[top]),
                              "" if aggregated else "  (no aggregator: is pkm_diagnostic_aggregator up?)"))
    branches: dict[str, Tree] = {"": root}
    for name in sorted(aggregated, key=lambda n: [part for part in n.split("/") if part]):
        parts = [part for part in name.split("/") if part]
        for depth in range(1, len(parts) + 1):
            path = "/".join(parts[:depth])
            if path in branches:
                continue
            status = aggregated.get("/" + path)
            if status is None:
                label = Text(parts[depth - 1])
            else:
                level = levels["/" + path]
                label = Text.assemble(parts[depth - 1], "  ",
                                      (_LEVEL_NAME.get(level, str(level)), _LEVEL_STYLE.get(level, "red")),
                                      "  ", status.message)
            branches[path] = branches["/".join(parts[:depth - 1])].add(label)
    return root


def render_tables(client: Any, side_by_side: bool = True) -> Any:
    """A rich renderable of the machine's live state (margins, joints, controller, diagnostics)
    with the aggregated diagnostics tree beside it (below it when not side_by_side)."""

    def cell(value: float, fmt: str = "{:.4f}") -> str:
        return fmt.format(value) if math.isfinite(value) else str(value)

    margins = Table(title="singularity margins (dimensionless)", expand=True)
    for col in ("source", "status", "scale", "margin", "binding", "lambda_1", "lambda_2", "m_a", "m_b",
                "x [m]", "y [m]", "beta [rad]"):
        margins.add_column(col)
    for key in ("commanded", "measured"):
        m = client.get(key)
        if m is None:
            margins.add_row(key, Text("no data", style="magenta"))
            continue
        style = _LEVEL_STYLE[_WATCHDOG_LEVEL.get(int(m.status), ERROR)]
        margins.add_row(key, Text(WatchdogStatus.label_of(int(m.status)), style=style),
                        cell(m.velocity_scale, "{:.2f}"), Text(cell(m.margin), style=style), m.binding,
                        cell(m.lambda_1), cell(m.lambda_2), cell(m.m_a), cell(m.m_b),
                        cell(m.x), cell(m.y), cell(m.beta))
    joints = Table(title="/joint_states", expand=True)
    for col in ("joint", "position [m]", "velocity [m/s]", "effort [N]", "reference [m]", "error [m]"):
        joints.add_column(col)
    js, state = client.get("joints"), client.get("state")
    if js is not None:
        for i, name in enumerate(js.name):
            ref = f"{state.reference_positions[i]:.6f}" if state is not None else "-"
            err = f"{state.error_positions[i]:.2e}" if state is not None else "-"
            joints.add_row(name, cell(js.position[i], "{:.6f}"), cell(js.velocity[i], "{:.4f}"),
                           cell(js.effort[i], "{:.2f}") if i < len(js.effort) else "-", ref, err)
    controller = Table(title="controller", expand=True)
    for col in ("mode", "status", "reason", "reference (x, y, beta)", "goal", "arrived"):
        controller.add_column(col)
    if state is not None:
        controller.add_row(ControllerMode.label_of(state.mode),
                           Text(CommandStatus.label_of(state.status),
                                style=_LEVEL_STYLE[_controller_level(state.status)]),
                           state.reason, ", ".join(f"{v:.4f}" for v in state.reference_tool),
                           ", ".join(f"{v:.4f}" for v in state.goal_tool), str(state.arrived))
    diag = Table(title="/diagnostics", expand=True)
    for col in ("name", "level", "message", "hardware_id"):
        diag.add_column(col)
    with client._lock:
        statuses = sorted(client.diagnostics.items())
    for name, status in statuses:
        level = diagnostic_level(status.level)
        diag.add_row(name, Text(_LEVEL_NAME.get(level, str(level)), style=_LEVEL_STYLE.get(level, "red")),
                     status.message, status.hardware_id)
    tables = Group(controller, margins, joints, diag)
    with client._lock:
        aggregated = dict(getattr(client, "aggregated", {}))
    tree = aggregated_tree(aggregated)
    if not side_by_side:
        return Group(tables, tree)
    layout = Table.grid(expand=True)
    layout.add_column(ratio=3)
    layout.add_column(ratio=2)
    layout.add_row(tables, tree)
    return layout
