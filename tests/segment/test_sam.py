"""The SAM segmenter on a tiny random ``transformers.SamModel`` saved offline: masks of the
image's size, the single-prompt mask equal to the model's own output, NMS against a slow
pairwise reference, and a clear error for a missing or wrong weights folder."""

import numpy as np
import pytest

transformers = pytest.importorskip("transformers")
torch = pytest.importorskip("torch")

from mirascene.cli import main  # noqa: E402
from mirascene.segment.config import SamConfig  # noqa: E402
from mirascene.segment.sam import SamSegmenter, grid_points, mask_nms  # noqa: E402

SIZE = 64
OPEN = dict(iou_threshold=0.0, stability_threshold=0.0, nms_iou=1.0, min_area=0.0, max_area=1.0)
"""Filters that keep every mask (a random model's scores are meaningless)."""


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    """A random SAM with tiny encoder / prompt encoder / mask decoder, and its processor (64 px
    input), written with ``save_pretrained`` into a temporary folder."""
    from transformers import SamConfig as HfSamConfig
    from transformers import SamImageProcessor, SamModel, SamProcessor
    from transformers.utils import logging

    logging.set_verbosity_error()
    torch.manual_seed(0)
    vision = transformers.SamVisionConfig(
        hidden_size=32,
        output_channels=16,
        num_hidden_layers=2,
        num_attention_heads=2,
        image_size=SIZE,
        patch_size=16,
        window_size=2,
        global_attn_indexes=[1],
        num_pos_feats=8,
        mlp_dim=32,
    )
    prompt = transformers.SamPromptEncoderConfig(
        hidden_size=16, image_size=SIZE, patch_size=16, mask_input_channels=4
    )
    decoder = transformers.SamMaskDecoderConfig(
        hidden_size=16,
        mlp_dim=32,
        num_hidden_layers=1,
        num_attention_heads=2,
        iou_head_hidden_dim=16,
    )
    config = HfSamConfig(
        vision_config=vision.to_dict(),
        prompt_encoder_config=prompt.to_dict(),
        mask_decoder_config=decoder.to_dict(),
    )
    folder = tmp_path_factory.mktemp("sam")
    SamModel(config).eval().save_pretrained(folder)
    size = {"longest_edge": SIZE}
    SamProcessor(
        SamImageProcessor(size=size, pad_size={"height": SIZE, "width": SIZE})
    ).save_pretrained(folder)
    return folder


def _image(h=40, w=56, seed=0):
    return (np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8)


def test_masks_have_the_image_size(weights):
    image = _image()
    seg = SamSegmenter(weights, SamConfig(points_per_side=4, **OPEN))(image)
    assert seg.method == "sam" and seg.count >= 1
    assert seg.masks.shape == (seg.count, 40, 56) and seg.masks.dtype == bool
    assert (seg.masks.sum(0) <= 1).all()  # disjoint
    assert np.all(np.diff(seg.scores) <= 0)  # best first


def test_one_prompt_gives_the_models_best_mask(weights):
    """Reference: the model and processor called directly on the image centre."""
    from transformers import SamModel, SamProcessor

    image = _image(seed=1)
    seg = SamSegmenter(weights, SamConfig(points_per_side=1, **OPEN))(image)
    model = SamModel.from_pretrained(weights).eval()
    processor = SamProcessor.from_pretrained(weights)
    inputs = processor(images=image, input_points=[[[[28.0, 20.0]]]], return_tensors="pt")
    with torch.no_grad():
        out = model(
            pixel_values=inputs["pixel_values"],
            input_points=inputs["input_points"],
            multimask_output=True,
        )
    masks = processor.image_processor.post_process_masks(
        out.pred_masks, inputs["original_sizes"], inputs["reshaped_input_sizes"]
    )[0][0].numpy()  # (3, H, W)
    iou = out.iou_scores[0, 0].numpy()
    nonempty = [k for k in range(3) if masks[k].any()]
    best = max(nonempty, key=lambda k: iou[k])
    assert seg.scores[0] == pytest.approx(iou[best], abs=1e-5)
    assert (seg.masks[0] == masks[best]).mean() > 0.999


def test_filters_drop_masks(weights):
    strict = {**OPEN, "iou_threshold": 1.0}
    seg = SamSegmenter(weights, SamConfig(points_per_side=2, **strict))(_image())
    assert seg.count == 0 and seg.masks.shape == (0, 40, 56)


def test_nms_against_a_pairwise_reference():
    rng = np.random.default_rng(3)
    masks = rng.random((12, 10, 10)) > 0.5
    masks[5] = masks[2]  # a duplicate
    scores = rng.random(12)
    keep = mask_nms(masks, scores, 0.4)
    ref = []
    for i in np.argsort(-scores):
        ious = [(masks[i] & masks[j]).sum() / (masks[i] | masks[j]).sum() for j in ref]
        if all(v <= 0.4 for v in ious):
            ref.append(int(i))
    assert keep.tolist() == ref and not {2, 5} <= set(ref)


def test_grid_points_are_cell_centres():
    pts = grid_points(2, 40, 60)
    assert pts.tolist() == [[15.0, 10.0], [45.0, 10.0], [15.0, 30.0], [45.0, 30.0]]


def test_missing_or_wrong_folder_is_a_clear_error(tmp_path, weights):
    with pytest.raises(ValueError, match="missing") as err:
        SamSegmenter(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(err.value) and "\n" not in str(err.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="not a SAM weights folder"):
        SamSegmenter(tmp_path / "empty")


def test_cli_names_the_missing_folder(tmp_path, capsys):
    image = tmp_path / "scene.png"
    from PIL import Image

    Image.fromarray(_image()).save(image)
    np.save(tmp_path / "depth.npy", np.ones((40, 56), np.float32))
    argv = ["reconstruct", "--image", str(image), "--depth", str(tmp_path / "depth.npy")]
    argv += ["--fov", "60", "--masks", "sam", "--sam-weights", str(tmp_path / "none")]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert str(tmp_path / "none") in err and "missing" in err
    assert not (tmp_path / "out").exists()


def test_cli_sam_writes_its_masks(tmp_path, weights):
    """``reconstruct --masks sam --sam-weights DIR --sam-preset tiny``: the segment stage writes
    ``OUT/masks/masks.json`` (a random model's masks fail SAM's filters: there may be none)."""
    import json

    from PIL import Image

    Image.fromarray(_image()).save(tmp_path / "scene.png")
    np.save(tmp_path / "depth.npy", np.full((40, 56), 2.0, np.float32))
    argv = ["reconstruct", "--image", str(tmp_path / "scene.png"), "--fov", "60"]
    argv += [
        "--depth",
        str(tmp_path / "depth.npy"),
        "--masks",
        "sam",
        "--sam-weights",
        str(weights),
    ]
    assert main([*argv, "--sam-preset", "tiny", "--out", str(tmp_path / "out")]) == 0
    index = json.loads((tmp_path / "out" / "masks" / "masks.json").read_text())
    assert index["method"] == "sam" and index["count"] == len(index["scores"])
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["stages"]["segment"]["method"] == "sam"
    assert len(report["objects"]) == index["count"]
