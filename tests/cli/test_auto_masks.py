"""``mira-scene reconstruct --image I --depth D --masks auto`` end to end on a generated case
(the predictor: the ground truth of whichever object a segmented mask covers), its masks and
scores in ``OUT/masks/``, the cached ``segment`` stage, and ``mira-scene evaluate`` on it:
objects matched by their masks, unmatched ground truth failed, unmatched predictions counted as
false positives."""

import csv
import json
import sys
import types
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from mirascene.cli import main
from mirascene.depth import DepthMap
from mirascene.formats.cases import read_case, write_case
from mirascene.reconstruction.pipeline import OraclePredictor
from mirascene.segment import GeometricSegmenter


class _OverlapOracle(OraclePredictor):
    """The oracle of the GT object that segmented mask ``index`` overlaps most."""

    def __init__(self, case, depth):
        super().__init__(
            [o.mesh for o in case.objects],
            [o.pose for o in case.objects],
            depth,
            occupancy_resolution=32,
        )
        self.gt_masks = case.masks

    def __call__(self, scene, crop, index):
        overlap = (self.gt_masks & scene.masks[index]).sum((1, 2))
        masks = np.zeros((len(self.gt_masks), *scene.masks.shape[1:]), bool)
        best = int(np.argmax(overlap))
        masks[best] = scene.masks[index]
        return super().__call__(replace(scene, masks=masks), crop, best)


@pytest.fixture
def oracle(source, monkeypatch):
    _, case, depth = source
    stub = types.ModuleType("mirascene.reconstruction.predict")
    stub.load_predictor = lambda checkpoint=None, **kwargs: _OverlapOracle(case, depth)
    monkeypatch.setitem(sys.modules, "mirascene.reconstruction.predict", stub)


def _reconstruct(files, out, *extra):
    return main(
        [
            "reconstruct",
            "--image",
            str(files / "scene.png"),
            "--depth",
            str(files / "depth.npy"),
            "--intrinsics",
            str(files / "K.npy"),
            "--masks",
            "auto",
            "--ccm-resolution",
            "64",
            "--out",
            str(out),
            *extra,
        ]
    )


def _read_masks(folder, n):
    return np.stack(
        [np.asarray(Image.open(folder / f"{k:03d}.png").convert("L")) > 127 for k in range(n)]
    )


def _expected_matching(pred, gt):
    """Reference: masks of either side are pairwise disjoint, so a pair of IoU > 0.5 is the
    only one of either mask; every other ground-truth object is unmatched."""
    out = []
    for g in gt:
        ious = [(p & g).sum() / (p | g).sum() for p in pred]
        best = int(np.argmax(ious)) if ious else -1
        out.append(best if ious and ious[best] > 0.5 else None)
    return out


def test_auto_masks_end_to_end_and_cached(files, source, oracle, capsys):
    _, case, depth = source
    out = files / "out"
    assert _reconstruct(files, out) == 0
    index = json.loads((out / "masks" / "masks.json").read_text())
    assert index["method"] == "geometric" and index["cached"] is False
    # the masks on disk are what the segmenter makes of the same image and depth
    loaded = DepthMap(np.where(depth.valid, depth.depth, 0), depth.valid, depth.camera, "npy")
    seg = GeometricSegmenter()(case.image, loaded)
    assert index["count"] == seg.count >= 2 and index["scores"] == pytest.approx(seg.scores)
    assert (_read_masks(out / "masks", seg.count) == seg.masks).all()
    poses = json.loads((out / "poses.json").read_text())
    assert len(poses) == seg.count
    report = json.loads((out / "report.json").read_text())
    assert next(iter(report["stages"])) == "segment"
    assert report["stages"]["segment"]["computed"] == ["scene"]
    assert "segment (geometric)" in capsys.readouterr().out

    assert _reconstruct(files, out) == 0  # again: every stage loaded
    report = json.loads((out / "report.json").read_text())
    assert report["stages"]["segment"]["cached"] == ["scene"]
    assert all(not s["computed"] for s in report["stages"].values())
    assert json.loads((out / "masks" / "masks.json").read_text())["cached"] is True
    assert (_read_masks(out / "masks", seg.count) == seg.masks).all()

    assert _reconstruct(files, out, "--force", "segment") == 0  # segment and all after it
    report = json.loads((out / "report.json").read_text())
    assert all(s["cached"] == [] and s["computed"] for s in report["stages"].values())


def test_evaluate_matches_by_masks(files, source, oracle, capsys):
    """The GT case without its largest object: that object's prediction is a false positive;
    GT objects the segmenter missed are failed (``unmatched``)."""
    case_dir, _, _ = source
    case = read_case(case_dir)
    drop = int(np.argmax(case.masks.sum((1, 2))))
    keep = [k for k in range(case.num_objects) if k != drop]
    occ = None if case.occlusion is None else tuple(case.occlusion[k] for k in keep)
    gt_case = replace(
        case, masks=case.masks[keep], objects=[case.objects[k] for k in keep], occlusion=occ
    )
    write_case(files / "gt" / case_dir.name, gt_case)
    pred_dir = files / "pred" / case_dir.name
    assert _reconstruct(files, pred_dir) == 0
    count = json.loads((pred_dir / "masks" / "masks.json").read_text())["count"]
    pred = _read_masks(pred_dir / "masks", count)
    expected = _expected_matching(pred, gt_case.masks)
    fps = sorted(set(range(count)) - {p for p in expected if p is not None})
    assert None in expected and fps  # the case has both (else the test would prove nothing)

    argv = ["evaluate", "--pred", str(files / "pred"), "--gt", str(files / "gt")]
    argv += ["--out", str(files / "ev"), "--samples", "512", "--emd-samples", "64", "--quiet"]
    argv += ["--no-silhouettes", "--no-object-alignment", "--no-layout-alignment"]
    assert main(argv) == 0
    with open(files / "ev" / "objects.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(keep)
    for row, p in zip(rows, expected):
        if p is None:
            assert row["status"] == "unmatched" and row["placed"] == "0"
            assert float(row["cd"]) == 2.0 and float(row["icp_rot"]) == 180.0
        else:  # its own status (an oracle object may still fail to align)
            assert row["status"] != "unmatched" and row["placed"] == str(int(row["status"] == "ok"))
    doc = json.loads((files / "ev" / "metrics.json").read_text())
    assert doc["summary"]["false_positives"] == len(fps)
    scene = doc["scenes"][0]
    assert scene["matching"]["gt_to_pred"] == expected
    assert scene["matching"]["false_positives"] == fps
    assert f"{len(fps)} false positive" in capsys.readouterr().out
    assert "False positives" in (files / "ev" / "metrics.md").read_text()


def test_demo_shows_auto_masks_beside_the_ground_truth(tmp_path, capsys):
    """``mira-scene demo --masks auto`` (shipped checkpoint, one sampling step): the model run
    reconstructs from the segmented masks and ``masks.png`` holds image | GT | auto."""
    from mirascene.vis.colors import masks_to_rgb

    argv = ["demo", "--out", str(tmp_path), "--masks", "auto", "--no-oracle", "--seed", "1"]
    assert main([*argv, "--samples", "256", "--steps", "1"]) == 0
    text = capsys.readouterr().out
    assert "auto masks |" in text and str(tmp_path / "masks.png") in text
    (case_dir,) = (tmp_path / "data-seed1" / "cases").iterdir()
    case = read_case(case_dir)
    index = json.loads((tmp_path / "model" / "masks" / "masks.json").read_text())
    assert index["method"] == "geometric"
    auto = _read_masks(tmp_path / "model" / "masks", index["count"])
    poses = json.loads((tmp_path / "model" / "poses.json").read_text())
    assert len(poses) == index["count"]
    picture = np.asarray(Image.open(tmp_path / "masks.png").convert("RGB"))
    h, w = case.image.shape[:2]
    assert picture.shape == (h, 3 * w + 8, 3)
    assert (picture[:, :w] == case.image).all()
    assert (picture[:, w + 4 : 2 * w + 4] == masks_to_rgb(case.image, case.masks)).all()
    assert (picture[:, 2 * w + 8 :] == masks_to_rgb(case.image, auto)).all()
