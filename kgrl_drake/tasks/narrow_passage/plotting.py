"""Matplotlib drawings of the narrow-passage world and of a Drake diagram's system graph
(headless: no graphviz needed), and the env's ``rgb_array`` frames."""
from __future__ import annotations

import numpy as np


def draw_world(ax, scenario, *, show_margins: bool = False):
    """Walls (grey), obstacle (red), restricted zone x >= 0.6 (hatched), start and goal."""
    from matplotlib.patches import Circle, Rectangle

    for w in scenario.walls:
        ax.add_patch(Rectangle(w.lo, *w.size, color="0.45", zorder=2))
    if show_margins:
        m = scenario.methods.safe_residual.margin
        for w in scenario.passage_walls:
            ax.add_patch(Rectangle(w.lo - m, *(w.size + 2 * m), fill=False, ls=":",
                                   ec="0.3", zorder=2))
    obstacle = scenario.obstacle
    ax.add_patch(Circle(obstacle.center, obstacle.radius, color="tab:red",
                        zorder=3, label="obstacle"))
    ax.add_patch(Circle(obstacle.center, obstacle.radius + scenario.reward.obstacle_margin,
                        fill=False, ls="--", ec="tab:red", zorder=3))
    ax.axvspan(scenario.restricted_zone.x_min, 1.0, color="tab:orange", alpha=0.15, hatch="//",
               zorder=1, label="restricted zone x ≥ 0.6")
    ax.plot(*scenario.start, "ks", label="start", zorder=4)
    ax.add_patch(Circle(scenario.goal.position, scenario.goal.tolerance, color="tab:green", alpha=0.5,
                        zorder=3, label="goal"))
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax


def draw_system_graph(diagram, ax):
    """Draw ``diagram``'s subsystems and connections (one level) with networkx."""
    import networkx as nx

    g = nx.DiGraph()
    for s in diagram.GetSystems():
        g.add_node(s.get_name())
    labels = {}
    for (dst, in_idx), (src, out_idx) in diagram.connection_map().items():
        edge = (src.get_name(), dst.get_name())
        name = src.get_output_port(out_idx).get_name()
        g.add_edge(*edge)
        labels.setdefault(edge, set()).add(name)
    pos = nx.kamada_kawai_layout(g)  # the plant's state feeds back: no layering
    nx.draw_networkx_nodes(g, pos, ax=ax, node_shape="s", node_size=2600, node_color="#dbe8f7",
                           edgecolors="0.3")
    nx.draw_networkx_labels(g, pos, ax=ax, font_size=7)
    nx.draw_networkx_edges(g, pos, ax=ax, arrows=True, arrowsize=12, node_size=2600,
                           connectionstyle="arc3,rad=0.12")
    nx.draw_networkx_edge_labels(g, pos, ax=ax, font_size=6, connectionstyle="arc3,rad=0.12",
                                 edge_labels={e: "\n".join(sorted(v)) for e, v in labels.items()})
    ax.set_axis_off()
    return g


def render_frame(scenario, path, *, size_px: int = 400) -> np.ndarray:
    """An RGB frame (size_px, size_px, 3) uint8 of the world and the robot's ``path`` so
    far ((K, 2) positions, the last one the robot now), drawn with matplotlib's Agg canvas
    (no pyplot, no window, no global figure state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    draw_world(ax, scenario)
    ax.set_axis_off()
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(path):
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=1.5, zorder=5)
        ax.plot(*path[-1], "o", color="tab:blue", ms=5, zorder=6)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
