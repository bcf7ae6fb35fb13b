"""Stage ``export``: a reconstruction written to an output folder, all its files as one set.

OUT/scene.glb            nodes object_NNN (canonical mesh + canonical-to-camera node matrix)
OUT/poses.json           per object: 4x4, s, R, t, inliers, inlier ratio, status, run id
OUT/objects/NNN.glb      canonical meshes (Y-up, as glTF expects)
OUT/ccm/NNN.npy, .png    full-image CCMs and their colours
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
from pathlib import Path

import numpy as np
from PIL import Image

from mirascene.assets.types import PosedObject
from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.formats.glb import write_object_glb, write_scene_glb
from mirascene.formats.manifest import POSES, REPORT, RUN_FIELD, file_entry, manifest, run_id
from mirascene.formats.transaction import replacing
from mirascene.geometry.transforms import axis_angle_to_matrix
from mirascene.geometry.types import Sim3
from mirascene.reconstruction.pipeline import Reconstruction, SceneInput
from mirascene.render import Background, render
from mirascene.vis.colors import ccm_to_rgb, depth_to_rgb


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


def write_outputs(folder: str | os.PathLike, scene: SceneInput, rec: Reconstruction) -> dict:
    """Write every output of ``rec`` into ``folder``, a fresh folder (anything in it but
    ``stages/`` is taken for an output and goes into the manifest); returns the report.

    Objects that failed are left out of ``scene.glb`` and the pictures, and reported.
    ``poses.json`` and ``report.json`` come last, once every file they vouch for is written.
    """
    out = Path(folder)
    done = [o for o in rec.objects if o.fit is not None and o.fit.ok and o.mesh is not None]
    if done:
        write_scene_glb(
            out / "scene.glb",
            [o.mesh for o in done],
            [o.fit.transform for o in done],
            names=[f"object_{o.index:03d}" for o in done],
        )
    for o in done:
        write_object_glb(out / "objects" / f"{o.index:03d}.glb", o.mesh)
    for k in range(len(rec.ccms)):
        _npy(out / "ccm" / f"{k:03d}.npy", rec.ccms[k])
        _png(out / "ccm" / f"{k:03d}.png", ccm_to_rgb(rec.ccms[k], rec.ccm_valid[k]))
    d = scene.depth
    _npy(out / "pcm.npy", d.pcm)
    _png(out / "depth.png", depth_to_rgb(d.depth, d.valid))
    posed = [PosedObject(o.mesh, o.fit.transform) for o in done]
    _png(out / "overlay.png", _overlay(scene, posed))
    _png(out / "novel.png", _novel(scene, posed))
    poses = {
        f"object_{o.index:03d}": {"status": o.status, "message": o.message}
        | (o.fit.to_dict() if o.fit is not None else {})
        for o in rec.objects
    }
    poses = json.loads(json.dumps(poses))  # as a reader sees them, for the run id
    files = manifest(out, exclude=(POSES, REPORT))
    rid = run_id(files, poses)
    poses = {name: entry | {RUN_FIELD: rid} for name, entry in poses.items()}
    write_text_atomic(out / POSES, json.dumps(poses, indent=2))
    files[POSES] = file_entry(out / POSES)
    report = {
        "run": {"id": rid, "files": dict(sorted(files.items()))},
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
    }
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


def _novel(scene: SceneInput, posed: list, degrees: float = 35.0) -> np.ndarray:
    """The scene turned by ``degrees`` about the vertical axis through its centre."""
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
    res = render(objs, scene.depth.camera, background=sky, amodal=False)
    return _u8(res.rgb)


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


__all__ = ["write_outputs", "write_reconstruction"]
