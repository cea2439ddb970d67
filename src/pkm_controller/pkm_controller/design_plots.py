"""Figures of the design method (matplotlib, Agg backend): PNG files like the paper's.

- `plot_workspace`: the Cartesian workspace with the lambda field, the singular curves, the
  isotropic point S and both optimal squares (paper Figs. 5-6).
- `plot_beta_map`: the range of beta over (L1, L2) with the best L2 per L1 (paper Fig. 8).
- `plot_leg3_margins`: m_a and m_b over the square at beta_min, 0 and beta_max.

Axes in m and degrees. Each function returns the path it wrote.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

# The backend is chosen before pyplot is imported (ruff's isort keeps this order).
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon

from pkm_controller import design
from pkm_controller.kinematics import Geometry, Thresholds, margins_vec

_DPI = 110
_COLORS = {"a": "tab:blue", "b": "tab:red"}


def plot_workspace(L: float, thresholds: Thresholds, squares: dict[str, design.SquareResult],
                   path: Path, grid_points: int = 401) -> Path:
    """Workspace |x|, |y| < L with lambda_2 / lambda_1 in colour inside the band, the band's edges,
    the singular curves, S and the optimal squares with their binding points."""
    u = np.linspace(-L, L, grid_points)
    x, y = np.meshgrid(u, u)
    m = margins_vec(Geometry(L=L, thresholds=thresholds), x, y, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        inside = ((m.lambda_1 >= thresholds.lambda_min) & (m.lambda_2 <= thresholds.lambda_max)
                  & (m.det_a > 0.0))
        ratio = np.where(inside, m.lambda_2 / m.lambda_1, np.nan)
    fig, ax = plt.subplots(figsize=(6.6, 7.4))
    image = ax.pcolormesh(x, y, ratio, cmap="viridis", shading="auto", vmin=1.0,
                          vmax=thresholds.lambda_max / thresholds.lambda_min)
    fig.colorbar(image, ax=ax, label="lambda_2 / lambda_1 (1 = isotropic) inside the band",
                 shrink=0.8)
    with np.errstate(invalid="ignore"):
        ax.contour(x, y, m.lambda_1, levels=[thresholds.lambda_min], colors="k", linewidths=1.0,
                   linestyles="--")
        ax.contour(x, y, np.where(m.det_a > 0, m.lambda_2, np.nan), levels=[thresholds.lambda_max],
                   colors="k", linewidths=1.0, linestyles=":")
        ax.contour(x, y, m.det_a, levels=[0.0], colors="m", linewidths=1.5)
    # Serial singularities (p - a_i).e_i = 0 lie on |x| = L and |y| = L: the frame of the plot.
    ax.plot([-L, L, L, -L, -L], [-L, -L, L, L, -L], color="m", linestyle="-.", linewidth=1.5)
    handles = [
        Line2D([], [], color="k", linestyle="--", label=f"lambda_1 = {thresholds.lambda_min:.3g}"),
        Line2D([], [], color="k", linestyle=":", label=f"lambda_2 = {thresholds.lambda_max:.3g}"),
        Line2D([], [], color="m", label="parallel singularity (det A = 0)"),
        Line2D([], [], color="m", linestyle="-.", label="serial singularities (|x|, |y| = L)"),
    ]
    ax.plot([0.0], [0.0], marker="*", color="w", markeredgecolor="k", markersize=14)
    handles.append(Line2D([], [], marker="*", color="w", markeredgecolor="k", markersize=12,
                              linestyle="", label="isotropic point S"))
    for kind, square in squares.items():
        if square.status is not design.DesignStatus.OK:
            continue
        color = _COLORS.get(kind, "tab:orange")
        corners = square.workspace().corners()
        ax.add_patch(Polygon(corners, closed=True, fill=False, edgecolor=color, linewidth=2.0))
        for p in square.binding:
            ax.plot([p.x], [p.y], "o", color=color, markersize=5)
        handles.append(Line2D([], [], color=color, linewidth=2,
                                  label=f"square ({kind}): side {square.side:.4f} m, "
                                        f"area {square.area:.4f} m^2"))
    ax.set_aspect("equal")
    ax.set_xlim(-1.02 * L, 1.02 * L)
    ax.set_ylim(-1.02 * L, 1.02 * L)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"Useful workspace, L = {L:g} m (dots: binding points)")
    # Below the axes, so that it hides nothing of the workspace.
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_beta_map(beta_map: design.BetaMap, path: Path, *, design_point: tuple[float, float] | None = None,
                  square_label: str = "") -> Path:
    """Range of beta (deg) over (L1, L2) (m), the best L2 per L1 (hollow where it is on the edge of
    the searched range) and the line L2 = 1.8 L1 of the paper."""
    l1 = beta_map.L1s
    l2 = beta_map.L2s
    degrees = np.degrees(beta_map.ranges)
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    levels = np.arange(0.0, max(10.0, float(degrees.max())) + 10.0, 10.0)
    filled = ax.contourf(l1, l2, degrees.T, levels=levels, cmap="magma")
    fig.colorbar(filled, ax=ax, label="range of beta (deg)")
    lines = ax.contour(l1, l2, degrees.T, levels=levels[::3], colors="w", linewidths=0.5)
    ax.clabel(lines, fmt="%.0f", fontsize=7)
    inner = [b for b in beta_map.best if not b.at_edge]
    edge = [b for b in beta_map.best if b.at_edge]
    if inner:
        ax.plot([b.L1 for b in inner], [b.L2 for b in inner], "o", color="c", markersize=4,
                label="best L2 for each L1")
    if edge:
        ax.plot([b.L1 for b in edge], [b.L2 for b in edge], "o", markerfacecolor="none",
                markeredgecolor="c", markersize=4, label="best L2 on the edge of the grid")
    ax.plot(l1, 1.8 * l1, "--", color="w", linewidth=1.0, label="L2 = 1.8 L1 (paper)")
    if design_point is not None:
        ax.plot([design_point[0]], [design_point[1]], "*", color="y", markeredgecolor="k",
                markersize=12, label=f"design L1 = {design_point[0]:g}, L2 = {design_point[1]:g} m")
    ax.set_xlim(float(l1[0]), float(l1[-1]))
    ax.set_ylim(float(l2[0]), float(l2[-1]))
    ax.set_xlabel("L1 (m)")
    ax.set_ylabel("L2 (m)")
    ax.set_title(f"Range of beta, {square_label} side {beta_map.side:.4f} m, "
                 f"T = {beta_map.threshold:g}")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_leg3_margins(square: design.SquareResult, leg: design.LegResult, path: Path,
                      grid_points: int = 121) -> Path:
    """m_a and m_b (rows) over the square (in its frame d_j, d_n, m) at beta_min, 0, beta_max
    (columns), with the threshold's contour."""
    problem = design.LegProblem(leg.L1, leg.L2, square.center, square.side, square.angle,
                                leg.threshold)
    half = 0.5 * square.side
    u = np.linspace(-half, half, grid_points)
    d_j, d_n = np.meshgrid(u, u)
    betas = (leg.beta_min, 0.0, leg.beta_max)
    fig, axes = plt.subplots(2, 3, figsize=(9.6, 6.0), sharex=True, sharey=True)
    image: Any = None
    for col, beta in enumerate(betas):
        m_a, m_b = problem.margins(d_j, d_n, np.full(d_j.shape, beta))
        for row, (name, values) in enumerate((("m_a", m_a), ("m_b", m_b))):
            ax = axes[row, col]
            image = ax.pcolormesh(d_j, d_n, values, cmap="RdYlGn", vmin=0.0, vmax=1.0, shading="auto")
            with np.errstate(invalid="ignore"):
                if np.nanmin(values) < leg.threshold < np.nanmax(values):
                    ax.contour(d_j, d_n, values, levels=[leg.threshold], colors="k", linewidths=1.0)
            lowest = np.unravel_index(np.nanargmin(values), values.shape)
            ax.plot([d_j[lowest]], [d_n[lowest]], "kx", markersize=7)
            ax.set_title(f"{name} at beta = {math.degrees(beta):+.2f} deg\nmin {np.nanmin(values):.3f}",
                         fontsize=9)
            ax.set_aspect("equal")
            if row == 1:
                ax.set_xlabel("d_j (m)")
            if col == 0:
                ax.set_ylabel("d_n (m)")
    fig.colorbar(image, ax=axes, label="margin (1 = far from singular)", shrink=0.8)
    fig.suptitle(f"Leg 3 over square ({square.kind}), L1 = {leg.L1:g} m, L2 = {leg.L2:g} m, "
                 f"T = {leg.threshold:g} (x: minimum; line: T)", fontsize=10)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path
