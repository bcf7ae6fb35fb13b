"""``report.json`` says what made the folder: the package version, the resolved reconstruction
config (as the command line set it) and the predictor's fingerprint."""

import dataclasses
import json
import sys

from mirascene import __version__
from mirascene.cli import main
from mirascene.reconstruction.pipeline import ReconstructionConfig


def _run(files, *extra, resolution="48"):
    masks = sorted(str(p) for p in files.glob("mask_*.png"))
    args = ["reconstruct", "--image", str(files / "scene.png"), "--masks", *masks]
    args += ["--depth", str(files / "depth.npy"), "--intrinsics", str(files / "K.npy")]
    assert main([*args, "--ccm-resolution", resolution, "--out", str(files / "out"), *extra]) == 0
    return json.loads((files / "out" / "report.json").read_text())["provenance"]


def test_report_records_version_resolved_config_and_predictor(files, model):
    prov = _run(files)
    expected = ReconstructionConfig(ccm_resolution=48)
    assert prov["version"] == __version__
    assert prov["config"] == json.loads(json.dumps(dataclasses.asdict(expected)))
    assert prov["predictor"].startswith("oracle")  # the stub predictor's own fingerprint


def test_a_different_setting_is_visible_in_the_report(files, model):
    a = _run(files)["config"]
    b = _run(files, resolution="40")["config"]
    assert a["ccm_resolution"] == 48 and b["ccm_resolution"] == 40
    rest = "ccm_resolution"
    assert {k: v for k, v in a.items() if k != rest} == {k: v for k, v in b.items() if k != rest}


def test_stage_config_options_reach_the_resolved_config(files, model):
    """``--align-*``, ``--correspondence-*`` and ``--physics-*`` come from the stage configs and
    set exactly the fields they name."""
    extra = ["--align-alpha", "0.05", "--physics-floor-threshold", "0.03"]
    got = _run(files, *extra, "--correspondence-edge-relax-factors", "2", "3")["config"]
    base = ReconstructionConfig(ccm_resolution=48)
    physics = dataclasses.replace(
        base.physics, floor=dataclasses.replace(base.physics.floor, threshold=0.03)
    )
    expected = dataclasses.replace(
        base,
        align=dataclasses.replace(base.align, alpha=0.05),
        correspondence=dataclasses.replace(base.correspondence, edge_relax_factors=(2.0, 3.0)),
        physics=physics,
    )
    assert got == json.loads(json.dumps(dataclasses.asdict(expected)))


def test_the_checkpoints_inlier_tolerance_is_the_default_and_the_command_line_wins(files, model):
    """A predictor that names ``align_alpha`` (a checkpoint's ``layout.align_alpha``) sets the
    align stage's tolerance; ``--align-alpha`` still overrides it."""
    stub = sys.modules["mirascene.reconstruction.predict"]
    plain = stub.load_predictor

    def with_alpha(*args, **kwargs):
        predictor = plain(*args, **kwargs)
        predictor.align_alpha = 0.1
        return predictor

    stub.load_predictor = with_alpha
    assert _run(files)["config"]["align"]["alpha"] == 0.1
    assert _run(files, "--align-alpha", "0.05")["config"]["align"]["alpha"] == 0.05
