"""What ``mira-scene view`` shows (:mod:`mirascene.vis.view_data`, and the viewer's handles):
a case folder's ground truth alone, a reconstruction's objects against its own files, the
ground truth as an overlay, the floor entry, and the one-line errors."""

from __future__ import annotations

import importlib.util
import json
import shutil

import numpy as np
import pytest
from PIL import Image

from mirascene.formats.cases import read_case
from mirascene.formats.glb import read_scene_glb
from mirascene.vis.view_data import is_case, load_view

needs_viser = pytest.mark.skipif(
    importlib.util.find_spec("viser") is None, reason="viser is not installed (the viewer extra)"
)


def test_a_case_folder_shows_its_ground_truth_alone(vis_case):
    case = read_case(vis_case)
    view = load_view(vis_case)
    assert is_case(vis_case) and view.objects == () and view.floor is None
    assert [g.name for g in view.gt] == [o.name for o in case.objects]
    for g, o in zip(view.gt, case.objects):
        assert np.allclose(g.posed_mesh().vertices, o.posed_mesh().vertices)
    assert np.array_equal(view.image, case.image)
    assert np.array_equal(view.object_pixels, case.masks.any(0))
    assert np.array_equal(view.pcm[case.valid], case.pcm[case.valid])
    assert not view.pcm[~case.valid].any()
    assert np.allclose(view.camera.intrinsics, case.camera.intrinsics)


def test_a_reconstruction_shows_its_objects_as_its_files_say(failed_recon, failed_name):
    view = load_view(failed_recon)
    poses = json.loads((failed_recon / "poses.json").read_text())
    placed = {o.name: o for o in read_scene_glb(failed_recon / "scene.glb")}
    assert [o.name for o in view.objects] == sorted(poses)
    assert view.gt == () and view.floor is None
    pcm = np.load(failed_recon / "pcm.npy")
    for o in view.objects:
        entry = poses[o.name]
        assert (o.status, o.inliers) == (entry["status"], entry.get("inliers"))
        assert (o.mesh is None) == (o.name not in placed) == (o.status != "ok")
        if o.mesh is not None:
            assert np.allclose(o.matrix, entry["matrix"])
            assert np.allclose(o.mesh.posed_mesh().vertices, placed[o.name].posed_mesh().vertices)
        # CCM points: the point map where ccm/NNN_valid.png, coloured round(255 (ccm + 0.5))
        index = o.name[7:]
        ccm = np.load(failed_recon / "ccm" / f"{index}.npy")
        valid = (
            np.asarray(Image.open(failed_recon / "ccm" / f"{index}_valid.png").convert("L")) > 127
        )
        valid &= pcm[..., 2] < 0
        assert np.array_equal(o.ccm_points, pcm[valid])
        expected = np.rint(255 * np.clip(ccm[valid] + 0.5, 0, 1)).astype(np.uint8)
        assert np.array_equal(o.ccm_colors, expected)
    failed = next(o for o in view.objects if o.name == failed_name)
    assert failed.status == "failed" and failed.mesh is None and failed.message


def test_the_case_adds_its_ground_truth_as_an_overlay(vis_recon, vis_case):
    view = load_view(vis_recon, case=vis_case)
    assert len(view.objects) == len(view.gt) == len(read_case(vis_case).objects)
    with pytest.raises(ValueError, match="a case folder; --case goes with a reconstruction"):
        load_view(vis_case, case=vis_case)


def test_the_floor_entry(vis_recon, tmp_path):
    poses = json.loads((vis_recon / "poses.json").read_text())
    (tmp_path / "poses.json").write_text(json.dumps(poses | {"floor": {"plane": [0, 2, 0, 3]}}))
    view = load_view(tmp_path)  # poses.json alone: no meshes, point map or camera
    assert np.allclose(view.floor, [0, 1, 0, 1.5])
    assert view.pcm is None and view.camera is None and all(o.mesh is None for o in view.objects)
    (tmp_path / "poses.json").write_text(json.dumps(poses | {"floor": {"plane": [0, 0, 0, 1]}}))
    with pytest.raises(ValueError, match=r"poses\.json: floor plane .* no finite normal"):
        load_view(tmp_path)


def test_a_folder_that_is_neither_is_one_line(tmp_path):
    with pytest.raises(ValueError, match="neither a reconstruction") as err:
        load_view(tmp_path)
    assert str(tmp_path) in str(err.value) and "\n" not in str(err.value)
    (tmp_path / "poses.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"poses\.json: unreadable"):
        load_view(tmp_path)


@needs_viser
def test_the_viewer_of_a_case_shows_the_ground_truth(vis_case):
    from mirascene.vis.viewer import Viewer

    viewer = Viewer(load_view(vis_case), port=0)
    try:
        assert viewer.meshes == {} and len(viewer.gt) == len(read_case(vis_case).objects)
        assert all(h.visible for h in viewer.gt.values())
        assert viewer.frustum is not None and viewer.points  # the camera and the point map
    finally:
        viewer.close()


@needs_viser
def test_the_viewer_of_a_reconstruction_and_its_case(vis_recon, vis_case, tmp_path):
    from mirascene.vis.viewer import Viewer

    out = tmp_path / "out"
    shutil.copytree(vis_recon, out)
    poses = json.loads((out / "poses.json").read_text())
    (out / "poses.json").write_text(json.dumps(poses | {"floor": {"plane": [0, 1, 0, 1]}}))
    view = load_view(out, case=vis_case)
    viewer = Viewer(view, port=0)
    try:
        assert set(viewer.meshes) == {o.name for o in view.objects}
        assert set(viewer.ccm) == {o.name for o in view.objects if len(o.ccm_points)}
        assert not any(h.visible for h in viewer.gt.values())  # the overlay starts off
        assert not any(h.visible for h in viewer.ccm.values())
        assert viewer.floor is not None
    finally:
        viewer.close()
