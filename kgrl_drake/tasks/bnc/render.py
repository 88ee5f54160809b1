"""Looking at the BNC world: camera views for meshcat and camera images from Drake's renderer.

Two views:

* ``arm``: the whole robot and the board in view, seen from the front right. The view is
  fitted to the bodies' current poses (a sphere around every body origin, grown by the
  link size), so it holds for any driver and start pose.
* ``close``: the plug and the jack, close enough to see the bayonet.

``camera_view(bnc, root_context, view)`` gives the eye and target points in World;
``set_meshcat_camera`` applies them to a Meshcat (a recording starts from it);
``render_rgb`` renders an RGB image of the same view with ``RenderEngineVtk`` through the
SceneGraph's ``QueryObject`` (no extra system in the diagram), and ``render_view`` does
so for a named view: the BNC env's ``rgb_array`` frame. VTK renders headless through EGL
here; the renderer is added to the SceneGraph's Context on first use, since a reset that
restores the default Context's parameters drops it.
"""
from __future__ import annotations

import math

import numpy as np

VIEWS = ("arm", "close")
RENDERER = "kgrl_vtk"
FOV_Y = math.radians(75.0)   # meshcat's default perspective camera
_VIEW_DIRECTION = np.array([0.09, -0.07, 0.045])  # from the target towards the eye
_LINK_RADIUS = 0.12          # m: how far a link's geometry reaches past its body origin


def camera_view(bnc, root_context, view: str = "arm") -> tuple[np.ndarray, np.ndarray]:
    """``(eye, target)`` in World for ``view`` ("arm" or "close") of the built BNC world
    ``bnc`` (a ``BncDiagram``) in its current state ``root_context``."""
    p_WT = np.asarray(bnc.X_WT_nominal.translation(), dtype=float)
    if view == "close":
        return p_WT + _VIEW_DIRECTION, p_WT - np.array([0.0, 0.0, 0.01])
    if view != "arm":
        raise ValueError(f"camera: expected one of {list(VIEWS)}, got {view!r}")
    from pydrake.multibody.tree import BodyIndex

    plant = bnc.plant
    plant_context = plant.GetMyContextFromRoot(root_context)
    # Body 0 is the world; the others are the arm's links, the plug, the board, the jack.
    points = np.array([plant.EvalBodyPoseInWorld(plant_context,
                                                 plant.get_body(BodyIndex(i))).translation()
                       for i in range(1, plant.num_bodies())] + [p_WT])
    target = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = float(np.max(np.linalg.norm(points - target, axis=1))) + _LINK_RADIUS
    distance = radius / math.sin(0.5 * FOV_Y)
    return target + distance * _VIEW_DIRECTION / np.linalg.norm(_VIEW_DIRECTION), target


def set_meshcat_camera(meshcat, eye, target) -> None:
    """Point meshcat's camera from ``eye`` at ``target`` (World); a recording keeps it."""
    meshcat.SetCameraPose(np.asarray(eye, dtype=float), np.asarray(target, dtype=float))


def X_WC_looking_at(eye, target, up=(0.0, 0.0, 1.0)):
    """The pose of a Drake camera (+Z forward, +X right, +Y down) at ``eye`` looking at
    ``target``, with ``up`` (World) pointing up in the image."""
    from pydrake.math import RigidTransform, RotationMatrix

    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)


def _has_normals(path: str) -> bool:
    with open(path) as f:
        return any(line.startswith("vn ") for line in f)


def _add_renderer(scene_graph, sg_context, source_id) -> None:
    """Add the VTK renderer (EGL: no display needed) to the SceneGraph's Context.

    VTK refuses OBJ meshes without normals; the plug's sleeve is built of such meshes,
    each a convex sector, so each is drawn as a ``Convex`` of the same file (VTK makes its
    normals) in place of the mesh, in this Context only.
    """
    from pydrake.geometry import (Convex, GeometryInstance, MakeRenderEngineVtk, Mesh,
                                  RenderEngineVtkParams, Role)

    inspector = scene_graph.get_query_output_port().Eval(sg_context).inspector()
    for gid in inspector.GetAllGeometryIds(Role.kPerception):
        shape = inspector.GetShape(gid)
        if not (isinstance(shape, Mesh) and shape.extension() == ".obj"):
            continue
        path = str(shape.source().path())
        if _has_normals(path):
            continue
        hull = GeometryInstance(inspector.GetPoseInFrame(gid), Convex(path, shape.scale3()),
                                f"{inspector.GetName(gid)}_render")
        new = scene_graph.RegisterGeometry(sg_context, source_id, inspector.GetFrameId(gid), hull)
        scene_graph.AssignRole(sg_context, source_id, new, inspector.GetPerceptionProperties(gid))
        scene_graph.RemoveRole(sg_context, source_id, gid, Role.kPerception)
    scene_graph.AddRenderer(sg_context, RENDERER, MakeRenderEngineVtk(
        RenderEngineVtkParams(backend="EGL")))


def render_rgb(bnc, root_context, eye, target, *, width: int = 640,
               height: int = 480) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 of the BNC world ``bnc`` in ``root_context``
    from ``eye`` towards ``target`` (World), rendered by VTK through the SceneGraph."""
    from pydrake.geometry import ClippingRange, ColorRenderCamera, RenderCameraCore
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo

    scene_graph = bnc.scene_graph
    sg_context = scene_graph.GetMyContextFromRoot(root_context)
    if not scene_graph.HasRenderer(sg_context, RENDERER):
        _add_renderer(scene_graph, sg_context, bnc.plant.get_source_id())
    core = RenderCameraCore(RENDERER, CameraInfo(width, height, FOV_Y),
                            ClippingRange(0.01, 20.0), RigidTransform())
    camera = ColorRenderCamera(core, show_window=False)
    query = scene_graph.get_query_output_port().Eval(sg_context)
    image = query.RenderColorImage(camera, scene_graph.world_frame_id(),
                                   X_WC_looking_at(eye, target))
    return np.array(image.data[:, :, :3], dtype=np.uint8, copy=True)


def render_view(bnc, root_context, view: str = "arm", *, width: int = 640,
                height: int = 480) -> np.ndarray:
    """The env's ``rgb_array`` frame: ``render_rgb`` from ``camera_view(bnc, ..., view)``."""
    return render_rgb(bnc, root_context, *camera_view(bnc, root_context, view), width=width,
                      height=height)
