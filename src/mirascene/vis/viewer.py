"""The interactive 3D viewer of ``mira-scene view`` (on ``viser``, the ``viewer`` extra).

It draws a :class:`~mirascene.vis.view_data.ViewScene` in the OpenGL camera frame (+Y up):

- ``/objects/object_NNN``: each placed mesh; a checkbox per object toggles it, clicking it (or
  picking it in the list) selects it, and the panel shows its status, inliers and pose;
- ``/points/scene`` and ``/points/objects``: the point map coloured by the image (the
  objects' pixels apart); ``/ccm/object_NNN``: each object's pixels coloured by its CCM, shown
  in place of ``/points/objects`` when "colour objects by CCM" is on;
- ``/camera``: the input camera's frustum with the image;
- ``/floor``: the floor plane, when ``poses.json`` records one;
- ``/gt/object_NNN``: the ground-truth meshes, a switchable overlay (on alone for a case).

The handles are kept on the :class:`Viewer` (``meshes``, ``gt``, ``points``, ``ccm``,
``frustum``, ``floor``), so a script or a test can change what is drawn. The server binds
``127.0.0.1`` unless told otherwise. ``viser`` is imported when a viewer is made; without it
the error says how to install it.
"""

from __future__ import annotations

import contextlib
import io
import threading
import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from mirascene.vis.colors import INSTANCE_COLOURS
from mirascene.vis.view_data import ViewObject, ViewScene

__all__ = ["MAX_POINTS", "Viewer", "import_viser"]

MAX_POINTS = 300_000
"""At most this many points of the point map are sent (a regular pixel stride)."""
CameraStart = Literal["overview", "input"]


def import_viser():
    """The ``viser`` module, or an ImportError that says how to install it."""
    try:
        import viser
    except ImportError as err:
        raise ImportError(
            f"the viewer needs viser ({err}); install it with pip install 'mirascene[viewer]'"
        ) from None
    return viser


class Viewer:
    """A running viewer of ``view`` at ``http://host:port`` (``port=0``: any free port)."""

    def __init__(
        self,
        view: ViewScene,
        host: str = "127.0.0.1",
        port: int = 8080,
        camera: CameraStart = "overview",
    ) -> None:
        viser = import_viser()
        self.view = view
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: the CLI prints the URL
            self.server = viser.ViserServer(host=host, port=port, label=view.title, verbose=False)
        self.host = host
        self.meshes: dict[str, object] = {}
        self.gt: dict[str, object] = {}
        self.points: dict[str, object] = {}
        self.ccm: dict[str, object] = {}
        self.frustum = None
        self.floor = None
        s = self.server.scene
        s.set_up_direction("+y")
        s.world_axes.visible = False
        self._extent = _extent(view)
        self._add_points()
        self._add_camera(camera)
        for k, o in enumerate(view.objects):
            if o.mesh is not None:
                colour = INSTANCE_COLOURS[k % len(INSTANCE_COLOURS)]
                mesh = _coloured(o.mesh.posed_mesh(), colour)
                self.meshes[o.name] = s.add_mesh_trimesh(f"/objects/{o.name}", mesh)
        for g in view.gt:
            m = g.posed_mesh()
            self.gt[g.name] = s.add_mesh_simple(
                f"/gt/{g.name}",
                np.asarray(m.vertices, np.float32),
                np.asarray(m.faces, np.uint32),
                color=(40, 200, 90),
                opacity=None if not view.objects else 0.45,
                visible=not view.objects,
            )
        if view.floor is not None:
            self._add_floor(view.floor)
        self._add_gui()

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def serve_forever(self) -> None:
        """Block until interrupted (Ctrl-C raises KeyboardInterrupt here)."""
        while True:
            time.sleep(3600)

    def close(self, timeout: float = 10.0) -> None:
        """Stop the server, waiting at most ``timeout`` seconds (viser's own thread is a daemon:
        a stop that hangs on a busy machine cannot keep the process alive after that)."""

        def stop() -> None:
            with contextlib.redirect_stdout(io.StringIO()):  # "(viser) Server stopped"
                self.server.stop()

        worker = threading.Thread(target=stop, name="mirascene-viewer-stop", daemon=True)
        worker.start()
        worker.join(timeout)

    # scene parts

    def _add_points(self) -> None:
        v, s = self.view, self.server.scene
        if v.pcm is None:
            return
        h, w = v.pcm.shape[:2]
        step = max(1, int(np.ceil(np.sqrt(h * w / MAX_POINTS))))
        pcm = v.pcm[::step, ::step]
        valid = pcm[..., 2] < 0
        image = (
            v.image[::step, ::step] if v.image is not None else np.full(pcm.shape, 160, np.uint8)
        )
        obj = v.object_pixels[::step, ::step] if v.object_pixels is not None else valid & False
        size = self._point_size(step)
        for name, sel in (("scene", valid & ~obj), ("objects", valid & obj)):
            if sel.any():
                self.points[name] = s.add_point_cloud(
                    f"/points/{name}", pcm[sel], image[sel], point_size=size, point_shape="square"
                )
        for o in v.objects:
            if len(o.ccm_points):
                self.ccm[o.name] = s.add_point_cloud(
                    f"/ccm/{o.name}",
                    o.ccm_points,
                    o.ccm_colors,
                    point_size=size,
                    point_shape="square",
                    visible=False,
                )

    def _point_size(self, step: int) -> float:
        """About 1.5 pixels of the input camera at the median depth."""
        v = self.view
        d = -v.pcm[..., 2][v.pcm[..., 2] < 0]
        f = v.camera.intrinsics[0, 0] if v.camera is not None else v.pcm.shape[1]
        return float(1.5 * step * (np.median(d) if len(d) else 1.0) / f)

    def _add_camera(self, start: CameraStart) -> None:
        v, cam = self.view, self.server.initial_camera
        centre, radius = self._extent
        if v.camera is not None:
            fov_y = 2.0 * np.arctan(v.camera.height / (2.0 * v.camera.intrinsics[1, 1]))
            self.frustum = self.server.scene.add_camera_frustum(
                "/camera",
                fov=float(fov_y),
                aspect=v.camera.width / v.camera.height,
                scale=0.1 * radius,
                image=v.image,
                wxyz=(0.0, 1.0, 0.0, 0.0),  # OpenCV (+Z forward, +Y down) to OpenGL: pi about X
                color=(60, 60, 60),
                visible=start == "overview",
            )
            cam.fov = float(fov_y)
        cam.up = (0.0, 1.0, 0.0)
        if start == "input":
            cam.position, cam.look_at = (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)
        else:  # above and right of the scene, the input camera's frustum off its centre
            cam.position = (0.45 * radius, 0.25 * radius, 0.2 * radius)
            cam.look_at = tuple(centre)

    def _add_floor(self, plane: np.ndarray) -> None:
        n, d = plane[:3], plane[3]
        centre, radius = self._extent
        foot = centre - (n @ centre + d) * n  # the scene centre dropped onto the plane
        z = np.array([0.0, 0.0, 1.0])  # the grid's normal before the rotation
        axis, c = np.cross(z, n), float(z @ n)
        if np.linalg.norm(axis) < 1e-9:
            wxyz = (1.0, 0.0, 0.0, 0.0) if c > 0 else (0.0, 1.0, 0.0, 0.0)
        else:
            half = np.arccos(np.clip(c, -1, 1)) / 2
            a = axis / np.linalg.norm(axis) * np.sin(half)
            wxyz = (float(np.cos(half)), *map(float, a))
        self.floor = self.server.scene.add_grid(
            "/floor", width=2 * radius, height=2 * radius, wxyz=wxyz, position=tuple(foot)
        )

    # panel

    def _add_gui(self) -> None:
        gui, v = self.server.gui, self.view
        with gui.add_folder("Layers"):
            self._toggle("point map", True, [*self.points.values()])
            if self.ccm:
                box = gui.add_checkbox("colour objects by CCM", False)

                @box.on_update
                def _(_) -> None:
                    for h in self.ccm.values():
                        h.visible = box.value
                    if "objects" in self.points:
                        self.points["objects"].visible = not box.value

            if self.frustum is not None:
                self._toggle("input camera", self.frustum.visible, [self.frustum])
            if self.gt:
                self._toggle("ground truth", not v.objects, list(self.gt.values()))
            if self.floor is not None:
                self._toggle("floor", True, [self.floor])
        if not v.objects:
            return
        with gui.add_folder("Objects"):
            for o in v.objects:
                label = f"{o.name} ({o.status})"
                if o.name in self.meshes:
                    self._toggle(label, True, [self.meshes[o.name]])
                else:
                    gui.add_markdown(f"{label}: not placed")
            names = [o.name for o in v.objects]
            pick = gui.add_dropdown("selected", names, initial_value=names[0])
            info = gui.add_markdown(_describe(v.objects[0]))
            by_name = {o.name: o for o in v.objects}

            @pick.on_update
            def _(_) -> None:
                info.content = _describe(by_name[pick.value])

            for name, handle in self.meshes.items():
                handle.on_click(_selector(pick, name))

    def _toggle(self, label: str, value: bool, handles: list) -> None:
        box = self.server.gui.add_checkbox(label, value)
        for h in handles:
            h.visible = value

        @box.on_update
        def _(_) -> None:
            for h in handles:
                h.visible = box.value


def _selector(pick, name: str) -> Callable:
    def select(_event) -> None:
        pick.value = name

    return select


def _describe(o: ViewObject) -> str:
    """The panel text of one object: status, inliers, pose."""
    lines = [f"**{o.name}**: {o.status}" + (f" ({o.message})" if o.message else "")]
    if o.inliers is not None:
        ratio = f" ({o.inlier_ratio:.1%})" if o.inlier_ratio is not None else ""
        lines.append(f"inliers: {o.inliers}{ratio}")
    if o.matrix is not None:
        m = np.asarray(o.matrix)
        scale = float(np.cbrt(abs(np.linalg.det(m[:3, :3]))))
        lines.append(f"scale: {scale:.4g}, t: ({', '.join(f'{x:.3f}' for x in m[:3, 3])})")
        lines += ["```", *(" ".join(f"{x:8.4f}" for x in row) for row in m[:3]), "```"]
    return "\n\n".join(lines[:3]) + ("\n" + "\n".join(lines[3:]) if len(lines) > 3 else "")


def _coloured(mesh, colour):
    """``mesh`` as it is when it carries colours, else in its instance colour."""
    if getattr(mesh.visual, "kind", None) in ("vertex", "face", "texture"):
        return mesh
    mesh.visual.vertex_colors = np.append(np.asarray(colour, np.uint8), 255)
    return mesh


def _extent(view: ViewScene) -> tuple[np.ndarray, float]:
    """Centre of what is drawn (meshes, else the point map) and its distance from the input
    camera, for the start view and the sizes of the frustum and the floor."""
    pts = [o.mesh.posed_mesh().vertices for o in view.objects if o.mesh is not None]
    pts += [g.posed_mesh().vertices for g in view.gt]
    if not pts and view.pcm is not None:
        pts = [view.pcm[view.pcm[..., 2] < 0]]
    if not sum(len(p) for p in pts):
        return np.array([0.0, 0.0, -1.0]), 1.0
    p = np.concatenate(pts)
    centre = (p.min(0) + p.max(0)) / 2
    return centre, float(max(np.linalg.norm(centre), 1e-3))
