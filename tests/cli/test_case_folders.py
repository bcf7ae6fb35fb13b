"""A folder of cases is validated like file inputs, case by case: a bad case is reported on one
line of stderr, its output folder is left as it was, the other cases are written, and the exit
status is 1 at the end. ``--depth-scale`` is refused where it cannot apply (a case folder's
metric depth, a monocular model) instead of being ignored. Far depth pixels (1e19 m inside an
object) are counted on stdout and in ``report.json`` and change no pose."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from mirascene.assets import AssetLibrary
from mirascene.cli import main
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.formats.cases import find_cases
from mirascene.formats.manifest import check_folder


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """Two generated cases (``cases/``)."""
    root = tmp_path_factory.mktemp("case_folders")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", root, 2, data_preset("tiny"), library, seed=11, progress=False)
    return root / "cases"


def _reconstruct(cases, out, *extra) -> int:
    args = ["reconstruct", str(cases), "--out", str(out), "--oracle", "--ccm-resolution", "32"]
    return main([*args, "--occupancy-resolution", "16", *extra])


def _snapshot(folder):
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def _break_valid_mask(case_dir):
    path = case_dir / "depth" / "gt" / "valid_mask.npy"
    np.save(path, np.zeros_like(np.load(path)))
    return path.parent  # the message names the depth source's depth.npy


def _nan_depth_marked_valid(case_dir):
    depth = case_dir / "depth" / "gt" / "depth.npy"
    np.save(depth, np.full_like(np.load(depth), np.nan))
    valid = case_dir / "depth" / "gt" / "valid_mask.npy"
    np.save(valid, np.ones_like(np.load(valid)))
    return depth.parent


@pytest.mark.parametrize("breaks", [_break_valid_mask, _nan_depth_marked_valid])
def test_a_bad_case_is_reported_and_the_others_are_written(generated, tmp_path, capsys, breaks):
    cases = tmp_path / "cases"
    shutil.copytree(generated, cases)
    names = [p.name for p in find_cases(cases)]
    out = tmp_path / "pred"
    assert _reconstruct(cases, out) == 0  # a first, good run of every case
    before = _snapshot(out / names[0])
    capsys.readouterr()
    bad_source = breaks(cases / names[0])
    assert _reconstruct(cases, out) == 1
    err = capsys.readouterr().err.strip().splitlines()
    # one line for the bad case, naming the file and the problem, and a closing count
    bad_lines = [line for line in err if line.startswith(f"{names[0]}: error: ")]
    assert len(bad_lines) == 1 and f"{bad_source}/depth.npy: " in bad_lines[0]
    assert "no valid depth" in bad_lines[0]
    assert err[-1] == f"mira-scene reconstruct: 1 of 2 cases failed ({names[0]})"
    assert not any("Traceback" in line for line in err)
    # the bad case's folder is the earlier run's, byte for byte; the next case is written
    assert _snapshot(out / names[0]) == before
    assert check_folder(out / names[1]) is not None  # the case after the bad one


def test_one_bad_case_alone_is_the_command_error(generated, tmp_path, capsys):
    case = tmp_path / "case"
    shutil.copytree(find_cases(generated)[0], case)
    bad_source = _break_valid_mask(case)
    assert _reconstruct(case, tmp_path / "out") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mira-scene reconstruct: error: ")
    assert f"{bad_source}/depth.npy: no valid depth" in err[0]
    assert not (tmp_path / "out").exists()


def test_depth_scale_is_refused_where_it_cannot_apply(generated, tmp_path, capsys):
    case = find_cases(generated)[0]
    assert _reconstruct(case, tmp_path / "out", "--depth-scale", "0.001") == 1
    err = capsys.readouterr().err
    assert "--depth-scale applies to a --depth file only" in err and "case folder" in err
    image = case / "input" / "scene.png"
    masks = [str(p) for p in sorted((case / "input").glob("mask_*.png"))]
    args = ["reconstruct", "--image", str(image), "--masks", *masks, "--fov", "60"]
    args += ["--depth-model", "moge", "--depth-weights", str(tmp_path), "--depth-scale", "2"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "--depth-scale applies to a --depth file only, not to --depth-model" in err
    assert not (tmp_path / "out").exists()


def test_far_depth_pixels_are_counted_and_move_no_pose(generated, tmp_path, capsys):
    clean = find_cases(generated)[0]
    case = tmp_path / "case"
    shutil.copytree(clean, case)
    folder = case / "depth" / "gt"
    depth, pcm = np.load(folder / "depth.npy"), np.load(folder / "camera_pts_map.npy")
    mask = np.asarray(Image.open(case / "input" / "mask_000.png")) > 0
    rows, cols = np.nonzero(mask & np.load(folder / "valid_mask.npy"))
    for i in (0, len(rows) // 2, len(rows) - 1):  # three pixels inside object 0, 1e19 m away
        r, c = rows[i], cols[i]
        pcm[r, c] *= np.float32(1e19 / depth[r, c])
        depth[r, c] = 1e19
    np.save(folder / "depth.npy", depth)
    np.save(folder / "camera_pts_map.npy", pcm)
    assert _reconstruct(clean, tmp_path / "clean") == 0
    capsys.readouterr()
    assert _reconstruct(case, tmp_path / "far") == 0
    assert "case: 3 far depth pixels flagged invalid" in capsys.readouterr().out
    assert json.loads((tmp_path / "far" / "report.json").read_text())["depth_far_pixels"] == 3
    a = json.loads((tmp_path / "clean" / "poses.json").read_text())
    b = json.loads((tmp_path / "far" / "poses.json").read_text())
    assert [v["status"] for v in b.values()] == [v["status"] for v in a.values()]
    for key in a:  # the three pixels are left out: the same correspondences but three
        for field in ("rotation", "translation", "scale"):
            np.testing.assert_allclose(b[key][field], a[key][field], atol=1e-3, err_msg=key)
