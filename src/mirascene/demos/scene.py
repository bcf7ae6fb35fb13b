"""The embedded end-to-end demo (``mira-scene demo``).

    render a seeded scene from asset families the checkpoint never saw (the data engine)
      -> reconstruct it with the model (crop -> predict -> ... -> export)
      -> reconstruct it in oracle mode (ground-truth CCM and occupancy: the ceiling of the
         stages after ``predict``)
      -> evaluate both against the ground truth with the paper's protocol

With ``masks="auto"`` the model run gets its masks from the geometric segmenter
(:mod:`mirascene.segment`, the ``segment`` stage of ``reconstruct --masks auto``) instead of the
case's, is evaluated by matching its masks to the ground truth, and ``masks.png`` shows the
image, the ground-truth masks and the auto masks side by side (the oracle keeps the GT masks).

Everything is seeded: the same seed and checkpoint give the same files and numbers.
"""

from __future__ import annotations

import io
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.depth import load_case_depth
from mirascene.evaluate.protocol import EvaluationConfig, SceneResult, evaluate_case
from mirascene.formats.cases import read_case
from mirascene.reconstruction.config import config_for_predictor
from mirascene.reconstruction.outputs import write_reconstruction
from mirascene.reconstruction.pipeline import OraclePredictor, Reconstructor, SceneInput
from mirascene.reconstruction.predict import DEFAULT_CHECKPOINT, ModelPredictor, SamplingConfig

FALLBACK_FAMILIES = ("chair", "lamp", "mug", "vase", "duck")
"""Demo families when a checkpoint records no held-out list (those of the shipped one)."""


@dataclass(frozen=True)
class DemoRun:
    """One reconstruction of the demo scene."""

    name: str
    """``model`` or ``oracle``."""
    out: Path
    """Its output folder (``mira-scene reconstruct`` layout)."""
    result: SceneResult
    """Paper metrics over every object (failed ones at the worst-case values)."""
    reconstructed: int
    """Objects with a pose and a mesh."""
    objects: int
    """Objects in the scene."""
    seconds: float


@dataclass(frozen=True)
class DemoResult:
    case: Path
    """The rendered case folder (input, depth and ground truth)."""
    families: tuple[str, ...]
    runs: tuple[DemoRun, ...]
    seconds: float
    masks_picture: Path | None = None
    """With ``masks="auto"``: image | ground-truth masks | auto masks (``out/masks.png``)."""
    scene_objects: int = 0
    """Ground-truth objects of the scene (a run's ``objects`` counts its own masks)."""


def held_out_families(checkpoint: str | os.PathLike | None) -> tuple[str, ...]:
    """The families ``checkpoint/training.json`` records as held out of its training data."""
    path = Path(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint) / "training.json"
    if path.is_file():
        families = json.loads(path.read_text()).get("held_out_families")
        if families:
            return tuple(families)
    return FALLBACK_FAMILIES


def render_demo_case(
    out: Path, seed: int, families: tuple[str, ...], objects=(3, 5), image_size: int | None = None
) -> Path:
    """One scene view of ``families`` at the ``tiny`` data preset (``image_size`` px if given);
    returns its case folder."""
    cfg = replace(data_preset("tiny"), scene_objects=tuple(objects))
    if image_size is not None:
        cfg = replace(cfg, image_size=image_size)
    library = AssetLibrary(families=families, seed=seed)
    generate("scenes", out, 1, cfg, library, seed=seed, preset="demo", progress=False)
    (case,) = sorted((out / "cases").iterdir())
    return case


def run_demo(
    out: str | os.PathLike,
    *,
    seed: int = 0,
    checkpoint: str | os.PathLike | None = None,
    steps: int | None = None,
    oracle: bool = True,
    evaluation: EvaluationConfig | None = None,
    device: str = "cpu",
    masks: str = "gt",
) -> DemoResult:
    """Render, reconstruct and evaluate the demo scene into ``out`` (see the module docstring).

    ``out/data-seed<seed>/cases/<name>`` holds the case, ``out/model`` and ``out/oracle`` the
    reconstructions (each with ``scene.glb``, ``overlay.png``, ``novel.png``, ...); ``masks``:
    ``gt`` (the case's) or ``auto`` (segmented, module docstring).
    """
    if masks not in ("gt", "auto"):
        raise ValueError(f"masks must be gt or auto, got {masks!r}")
    t0, out = time.perf_counter(), Path(out)
    sampling = SamplingConfig(steps=steps, seed=seed)  # checks both before anything is written
    families = held_out_families(checkpoint)
    case_dir = render_demo_case(out / f"data-seed{seed}", seed, families)
    case = read_case(case_dir)
    depth = load_case_depth(case_dir)
    scene = SceneInput(case.image, case.masks, depth)

    model = ModelPredictor.from_checkpoint(checkpoint, sampling, device)
    predictors = {"model": model}
    if oracle:
        predictors["oracle"] = OraclePredictor(
            [o.mesh for o in case.objects],
            [o.pose for o in case.objects],
            depth,
            occupancy_resolution=model.occupancy_resolution,
            exact_mesh=False,
        )
    config = config_for_predictor(model)  # the model's crops and tolerance, for both runs
    runs = []
    for name, predictor in predictors.items():
        t1, dest = time.perf_counter(), out / name
        if masks == "auto" and name == "model":
            scene_k, rec = _auto_reconstruction(predictor, config, scene, dest)
        else:
            scene_k = scene
            rec = Reconstructor(predictor, config, cache_dir=dest / "stages")(scene)
            write_reconstruction(dest, scene, rec)
        done = [
            o.index for o in rec.objects if o.fit is not None and o.fit.ok and o.mesh is not None
        ]
        result = _evaluate(dest, case_dir, evaluation or EvaluationConfig())
        runs.append(
            DemoRun(name, dest, result, len(done), len(rec.objects), time.perf_counter() - t1)
        )
    picture = None
    if masks == "auto":
        picture = _masks_picture(out / "masks.png", case.image, case.masks, scene_k.masks)
    seconds = time.perf_counter() - t0
    return DemoResult(case_dir, families, tuple(runs), seconds, picture, case.num_objects)


def _auto_reconstruction(predictor, config, scene: SceneInput, dest: Path):
    """``(scene with the auto masks, reconstruction)`` of ``scene`` into ``dest`` as
    ``reconstruct --masks auto`` makes it: segment stage cached, ``dest/masks/`` written."""
    from mirascene.formats.transaction import replacing
    from mirascene.reconstruction.outputs import write_outputs
    from mirascene.reconstruction.segmentation import apply_segmentation, run_segment
    from mirascene.segment import GeometricSegmenter

    with replacing(dest) as tmp:
        seg = run_segment(GeometricSegmenter(), scene.image, scene.depth, tmp / "stages")
        scene = apply_segmentation(scene, seg, tmp)
        rec = Reconstructor(predictor, config, cache_dir=tmp / "stages")(scene)
        write_outputs(tmp, scene, rec)
    return scene, rec


def _masks_picture(path: Path, image, gt_masks, auto_masks) -> Path:
    """``image | ground-truth masks | auto masks`` in instance colours, 4 px white between."""
    import numpy as np
    from PIL import Image

    from mirascene.formats.atomic import write_bytes_atomic
    from mirascene.vis.colors import masks_to_rgb

    gap = np.full((image.shape[0], 4, 3), 255, np.uint8)
    panels = [image, gap, masks_to_rgb(image, gt_masks), gap, masks_to_rgb(image, auto_masks)]
    buf = io.BytesIO()
    Image.fromarray(np.concatenate(panels, axis=1)).save(buf, format="PNG")
    write_bytes_atomic(path, buf.getvalue())
    return path


def _evaluate(dest: Path, case_dir: Path, config: EvaluationConfig) -> SceneResult:
    """Paper metrics over every object of the scene, as ``mira-scene evaluate`` scores them: an
    object that was not placed gets the worst-case values."""
    return evaluate_case(case_dir, dest / "scene.glb", config=config, poses=dest / "poses.json")


__all__ = ["FALLBACK_FAMILIES", "DemoResult", "DemoRun", "held_out_families", "run_demo"]
