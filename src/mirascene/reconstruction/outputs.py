"""Stage ``export``: a reconstruction written to an output folder, all its files as one set.

OUT/scene.glb            nodes object_NNN (canonical mesh + canonical-to-camera node matrix)
OUT/poses.json           per object: 4x4, s, R, t, inliers, inlier ratio, status, run id
OUT/objects/NNN.glb      canonical meshes (Y-up, as glTF expects)
OUT/ccm/NNN.npy, .png    full-image CCMs and their colours
OUT/ccm/NNN_valid.png    where each CCM is valid (0/255)
OUT/input.png            the input image
OUT/masks/NNN.png        the input masks (0/255)
OUT/camera.json          the camera of the depth: {"intrinsics": 3 x 3, "width", "height"}
OUT/report.html          a self-contained page of it all (mirascene.vis.report_page)
OUT/pcm.npy, depth.png   the scene point map and its depth as colours
OUT/overlay.png          the input with the posed meshes drawn over it
OUT/novel.png            the scene from a viewpoint turned about its centre
OUT/report.json          stage times, which objects each stage computed or loaded, statuses,
                         the run id and the manifest of every other file (size, SHA-256), and
                         the provenance: package version, the resolved reconstruction config,
                         the predictor's fingerprint (weights digest, sampling, seed)
OUT/stages/              the cached stage results (written by the Reconstructor, see
                         mirascene.reconstruction.stages), when it was given
                         ``cache_dir=OUT/stages``

The folder is written as one set (:mod:`mirascene.formats.transaction`): every file goes into a
fresh
hidden folder beside OUT, which replaces OUT at the end, so files of an earlier run that this
one does not write are gone and a failed or interrupted run leaves OUT as it was; the stage
cache is carried over. ``poses.json`` records the run id and ``report.json`` the manifest of the
files (:mod:`mirascene.formats.manifest`), so that a reader can check that the folder is one run's.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from PIL import Image

from mirascene.assets.types import PosedObject
from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.formats.glb import FLOOR_NODE, write_object_glb, write_scene_glb
from mirascene.formats.manifest import POSES, REPORT, RUN_FIELD, file_entry, manifest, run_id
from mirascene.formats.transaction import replacing
from mirascene.geometry.transforms import axis_angle_to_matrix
from mirascene.geometry.types import Sim3
from mirascene.reconstruction.physics_outputs import floor_object, physics_entry, physics_report
from mirascene.reconstruction.pipeline import Reconstruction, SceneInput
from mirascene.render import Background, render
from mirascene.vis.colors import ccm_to_rgb, depth_to_rgb
from mirascene.vis.report_page import read_report_page, write_report_page

CAMERA = "camera.json"
"""The camera of the run's depth, for viewers: ``{"intrinsics", "width", "height"}``."""


def write_reconstruction(out: str | os.PathLike, scene: SceneInput, rec: Reconstruction) -> dict:
    """Replace ``out`` with every output of ``rec`` as one set, keeping its stage cache
    ``out/stages``; returns the report (also written as ``report.json``).

    For a run whose cache should be part of the set too (a failed run then leaves even the
    cache as it was), reconstruct inside :func:`mirascene.formats.transaction.replacing` with
    ``cache_dir=tmp / "stages"`` and call :func:`write_outputs` there, as ``mira-scene
    reconstruct`` does.
    """
    with replacing(out) as tmp:
        return write_outputs(tmp, scene, rec)


def write_outputs(
    folder: str | os.PathLike, scene: SceneInput, rec: Reconstruction, *, floor: bool = True
) -> dict:
    """Write every output of ``rec`` into ``folder``, a fresh folder (anything in it but
    ``stages/`` is taken for an output and goes into the manifest); returns the report.
    Objects are placed at their adjusted poses where stage ``physics`` ran, and ``floor``
    (default) adds its floor node to ``scene.glb``
    (:mod:`mirascene.reconstruction.physics_outputs`).

    Objects that failed are left out of ``scene.glb`` and the pictures, and reported.
    ``poses.json`` and ``report.json`` come last, once every file they vouch for is written.
    """
    out = Path(folder)
    done = [o for o in rec.objects if o.fit is not None and o.fit.ok and o.mesh is not None]
    ground = floor_object(rec, done)
    extra = [] if ground is None or not floor else [ground]
    if done:
        write_scene_glb(
            out / "scene.glb",
            [o.mesh for o in done] + [g.mesh for g in extra],
            [rec.pose(o.index) for o in done] + [g.pose for g in extra],
            names=[f"object_{o.index:03d}" for o in done] + [FLOOR_NODE for _ in extra],
        )
    for o in done:
        write_object_glb(out / "objects" / f"{o.index:03d}.glb", o.mesh)
    for k in range(len(rec.ccms)):
        _npy(out / "ccm" / f"{k:03d}.npy", rec.ccms[k])
        _png(out / "ccm" / f"{k:03d}.png", ccm_to_rgb(rec.ccms[k], rec.ccm_valid[k]))
        _png(out / "ccm" / f"{k:03d}_valid.png", _mask_png(rec.ccm_valid[k]))
    _png(out / "input.png", scene.image)
    for k, mask in enumerate(scene.masks):
        _png(out / "masks" / f"{k:03d}.png", _mask_png(mask))
    d = scene.depth
    write_text_atomic(out / CAMERA, json.dumps(d.camera.to_dict(), indent=2))
    _npy(out / "pcm.npy", d.pcm)
    _png(out / "depth.png", depth_to_rgb(d.depth, d.valid))
    posed = [PosedObject(o.mesh, rec.pose(o.index)) for o in done]
    _png(out / "overlay.png", _overlay(scene, posed))
    _png(out / "novel.png", _novel(scene, posed, ground=ground))
    poses = {
        f"object_{o.index:03d}": {"status": o.status, "message": o.message}
        | (o.fit.to_dict() if o.fit is not None else {})
        | physics_entry(rec, o.index)
        for o in rec.objects
    }
    poses = json.loads(json.dumps(poses))  # as a reader sees them, for the run id
    report = {
        "stages_s": {k: round(v, 4) for k, v in rec.timings.items()},
        "stages": {
            stage: r | {"seconds": round(r["seconds"], 4)} for stage, r in rec.stages.items()
        },
        "objects": [
            {
                "index": o.index,
                "status": o.status,
                "message": o.message,
                "correspondences": o.correspondences,
            }
            for o in rec.objects
        ],
        "depth_source": d.source,
        "depth_far_pixels": d.far_pixels,
        "provenance": json.loads(json.dumps(rec.provenance, default=str)),
    } | physics_report(rec)
    return _seal(out, poses, report)


def add_metrics(folder: str | os.PathLike, metrics: Mapping[str, float | int | str]) -> dict:
    """Record a score of the output folder ``folder`` (scene metrics, name -> value): in
    ``report.json`` (``"metrics"``) and on ``report.html``; the run id and the manifest are
    renewed, since the page changes. Returns the report.

    To keep the folder one set, call it inside the run's transaction (on the hidden folder of
    :func:`mirascene.formats.transaction.replacing`, as ``mira-scene demo`` does).
    """
    out = Path(folder)
    report = json.loads((out / REPORT).read_text(encoding="utf-8"))
    poses = json.loads((out / POSES).read_text(encoding="utf-8"))
    poses = {n: {f: v for f, v in e.items() if f != RUN_FIELD} for n, e in poses.items()}
    report = {k: v for k, v in report.items() if k != "run"} | {"metrics": dict(metrics)}
    return _seal(out, poses, report)


def _seal(out: Path, poses: dict, report: dict) -> dict:
    """Write ``report.html``, then ``poses.json`` with the run id of every file and
    ``report.json`` with the manifest (``report`` gains ``"run"`` first); returns the report."""
    page = read_report_page(
        out,
        poses=poses,
        objects=report.get("objects", []),
        metrics=report.get("metrics"),
    )  # no paths on the page: the run id is the folder's content, wherever it was made
    write_report_page(out, page)
    files = manifest(out, exclude=(POSES, REPORT))
    rid = run_id(files, poses)
    poses = {name: entry | {RUN_FIELD: rid} for name, entry in poses.items()}
    write_text_atomic(out / POSES, json.dumps(poses, indent=2))
    files[POSES] = file_entry(out / POSES)
    report = {"run": {"id": rid, "files": dict(sorted(files.items()))}} | report
    write_text_atomic(out / REPORT, json.dumps(report, indent=2))
    return report


def _overlay(scene: SceneInput, posed: list) -> np.ndarray:
    """The posed meshes rendered from the input camera, blended over the image."""
    img = np.asarray(scene.image, dtype=np.float32) / 255.0
    if not posed:
        return scene.image
    res = render(posed, scene.depth.camera, background=Background.plain((0, 0, 0)), amodal=False)
    hit = (res.instance >= 0)[..., None]
    return _u8(np.where(hit, 0.35 * img + 0.65 * res.rgb, img))


def _novel(scene: SceneInput, posed: list, degrees: float = 35.0, ground=None) -> np.ndarray:
    """The scene turned by ``degrees`` about the vertical axis through its centre (with the
    ``ground`` floor, a camera-frame ``PosedObject``, as environment when given)."""
    if not posed:
        return np.full_like(scene.image, 255)
    centre = np.mean([p.pose.translation for p in posed], axis=0)
    turn = axis_angle_to_matrix(np.array([0.0, np.deg2rad(degrees), 0.0]))
    move = Sim3(1.0, turn, centre - turn @ centre)  # rotate about the centre, camera frame
    objs = [
        PosedObject(
            p.mesh, Sim3(p.pose.scale, turn @ p.pose.rotation, move.apply(p.pose.translation))
        )
        for p in posed
    ]
    sky = Background.gradient((1.0, 1.0, 1.0), (0.8, 0.8, 0.85))
    env = [] if ground is None else [PosedObject(ground.mesh, move, np.array([0.75, 0.75, 0.7]))]
    res = render(objs, scene.depth.camera, environment=env, background=sky, amodal=False)
    return _u8(res.rgb)


def _mask_png(mask: np.ndarray) -> np.ndarray:
    """A bool mask as a 0/255 grey-as-RGB picture (read back by ``read_mask``)."""
    return np.repeat(np.asarray(mask, dtype=np.uint8)[..., None] * 255, 3, axis=-1)


def _u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(x) * 255.0), 0, 255).astype(np.uint8)


def _png(path: Path, rgb: np.ndarray) -> None:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buf, format="PNG")
    write_bytes_atomic(path, buf.getvalue())


def _npy(path: Path, arr: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, np.asarray(arr), allow_pickle=False)
    write_bytes_atomic(path, buf.getvalue())


__all__ = ["CAMERA", "add_metrics", "write_outputs", "write_reconstruction"]
