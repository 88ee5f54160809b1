"""Active-constraint safety filter of the safe-residual baseline (paper Sec. IV-A, Fig. 4b).

"ACs stop the robot 0.02 units before the restricted zone and the walls. ACs implement
projection functions which project an unsafe robot position back to the safe zone before
sending it to the robot for execution."

The safe set for the robot centre is ``x <= x_restricted - margin`` minus every wall box
inflated by ``robot_radius + margin``. It is not convex (the gap), so the projection is
*predictive*: a command inside an inflated wall is pushed out through a face on the side
where the robot is now (the robot cannot pass through a wall, so the face on the far side
would only pull it into the wall). Among those faces the nearest one to the command wins.
Then the straight segment from the robot to the projected command is clipped where it
first enters an inflated wall, so a command around a corner does not drag the robot
through the corner (the robot tracks the command on a nearly straight path).
"""
from __future__ import annotations

import numpy as np


def inflated_boxes(walls, inflate: float) -> np.ndarray:
    """(W, 4) array of [x_lo, y_lo, x_hi, y_hi] for each wall, grown by ``inflate``."""
    return np.array([[*(w.lo - inflate), *(w.hi + inflate)] for w in walls], dtype=float)


def project_to_safe(cmd, robot, boxes: np.ndarray, x_max: float,
                    hard_boxes: np.ndarray | None = None, max_iter: int = 4,
                    lead=None) -> np.ndarray:
    """Project the commanded position ``cmd`` into the safe set seen from ``robot``.

    ``boxes``: :func:`inflated_boxes` grown by robot radius + margin (the safe set's
    holes); ``hard_boxes``: grown by the robot radius only (contact), used to clip the
    path when the robot is already inside a margin; ``x_max``: the constraint on x.
    A command inside a hole leaves through a face the robot is outside of (nearest to the
    command), or, if the robot itself is inside that hole's margin, through the face
    nearest to the robot (the way out). ``lead``: the displacement the robot's momentum
    will add (v · lead time); the path from ``robot + lead`` is clipped too.
    """
    p = np.array(cmd, dtype=float)
    r = np.asarray(robot, dtype=float)
    for _ in range(max_iter):
        moved = False
        p[0] = min(p[0], x_max)
        for box in boxes:
            if not _inside(p, box):
                continue
            x0, y0, x1, y1 = box
            faces = [(0, x0, r[0] <= x0), (0, x1, r[0] >= x1),
                     (1, y0, r[1] <= y0), (1, y1, r[1] >= y1)]
            outside = [f for f in faces if f[2]]
            if outside:
                axis, value, _ = min(outside, key=lambda f: abs(p[f[0]] - f[1]))
            else:
                axis, value, _ = min(faces, key=lambda f: abs(r[f[0]] - f[1]))
            p[axis] = value
            moved = True
        if not moved:
            break
    p[0] = min(p[0], x_max)
    starts = [r] if lead is None else [r, r + np.asarray(lead, dtype=float)]
    for start in starts:
        p = clip_segment(start, p, boxes)
        if hard_boxes is not None:
            # from inside a contact zone, the path starts at its nearest face, so a
            # command across the wall is clipped there instead of being let through
            p = clip_segment(_snap_out(start, hard_boxes), p, hard_boxes)
    if hard_boxes is not None:  # last line: never command into a wall's contact zone
        for box in hard_boxes:
            if _inside(p, box):
                x0, y0, x1, y1 = box
                faces = [(0, x0), (0, x1), (1, y0), (1, y1)]
                axis, value = min(faces, key=lambda f: abs(r[f[0]] - f[1]))
                p[axis] = value
    return p


def _snap_out(point, boxes) -> np.ndarray:
    q = np.array(point, dtype=float)
    for x0, y0, x1, y1 in boxes:
        if x0 < q[0] < x1 and y0 < q[1] < y1:
            faces = [(0, x0), (0, x1), (1, y0), (1, y1)]
            axis, value = min(faces, key=lambda f: abs(q[f[0]] - f[1]))
            q[axis] = value
    return q


def _inside(p, box) -> bool:
    return box[0] < p[0] < box[2] and box[1] < p[1] < box[3]


def _first_hit(a: np.ndarray, d: np.ndarray, boxes: np.ndarray):
    """(t, axis) of the first entry of a + t d, t in [0, 1], into a box interior, or
    (1.0, None). Boxes containing ``a`` are ignored."""
    t_hit, axis_hit = 1.0, None
    for box in boxes:
        if _inside(a, box):
            continue
        t0, t1, ax0 = 0.0, 1.0, None
        for axis in (0, 1):
            lo, hi = box[axis], box[axis + 2]
            if abs(d[axis]) < 1e-15:
                if not lo < a[axis] < hi:
                    t0, t1 = 1.0, 0.0
                    break
                continue
            ta, tb = (lo - a[axis]) / d[axis], (hi - a[axis]) / d[axis]
            if min(ta, tb) >= t0:
                t0, ax0 = min(ta, tb), axis
            t1 = min(t1, max(ta, tb))
        if t0 < t1 and t0 < t_hit and ax0 is not None:
            t_hit, axis_hit = t0, ax0
    return t_hit, axis_hit


def clip_segment(start, end, boxes: np.ndarray, slide: bool = True,
                 max_iter: int = 3) -> np.ndarray:
    """Move from ``start`` towards ``end`` without entering a box interior (slab method).

    At the first face hit the rest of the motion slides along that face (its normal
    component is dropped), as a virtual fixture does; ``slide=False`` stops at the hit.
    Boxes that contain the current start are ignored (moving out of them is allowed).
    """
    a = np.asarray(start, dtype=float).copy()
    b = np.asarray(end, dtype=float).copy()
    for _ in range(max_iter):
        d = b - a
        t, axis = _first_hit(a, d, boxes)
        if axis is None:
            return b
        hit = a + t * d
        if not slide:
            return hit
        rest = (1.0 - t) * d
        rest[axis] = 0.0
        a, b = hit, hit + rest
    return a
