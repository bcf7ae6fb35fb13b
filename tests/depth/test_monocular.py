"""Monocular depth models behind estimate_depth, with small random models built offline.

MoGe: a 2-layer, 32-wide DINOv2 is registered in dlr-moge's vendored hub module and goes through
the same ``_make_dinov2_model(pretrained=False)`` path as the official backbone names. Its point
head is *planted* (a few weights set by hand) so that it outputs the exact pinhole point map of a
known camera and depth ``z = exp(c + b u)``; everything else stays random. MoGe's own focal/shift
recovery must then give back that camera and depth, which the test computes independently.
Depth Anything: a tiny ``DepthAnythingConfig`` saved with ``save_pretrained``; the wrapper must
equal the model run directly on the same preprocessed tensor.
"""

import functools
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from mirascene.depth import DepthMap, align_to_reference, estimate_depth, make_camera
from mirascene.depth.monocular import clear_model_cache

H, W = 56, 70
FOV = 60.0
C0, B0, S0 = 0.7, 0.3, 1.8  # planted depth s * exp(c + b u)


@pytest.fixture(autouse=True)
def _fresh_cache():
    clear_model_cache()
    yield
    clear_model_cache()


def _image(seed=0):
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


# ----------------------------------------------------------------------------------------- MoGe


@pytest.fixture(scope="module")
def moge_backbone():
    """Register ``dinov2_vittest14`` (tiny ViT) in dlr-moge's hub module for this module."""
    pytest.importorskip("utils3d")
    pytest.importorskip("moge")
    from mirascene.depth.moge import import_moge_class

    import_moge_class("v2")
    import moge.model.dinov2.hub.backbones as hub
    from moge.model.dinov2.layers import MemEffAttention
    from moge.model.dinov2.layers import NestedTensorBlock as Block
    from moge.model.dinov2.models import vision_transformer as vits

    def vit_test(patch_size=14, num_register_tokens=0, **kwargs):
        return vits.DinoVisionTransformer(
            patch_size=patch_size,
            embed_dim=32,
            depth=2,
            num_heads=2,
            mlp_ratio=2,
            block_fn=functools.partial(Block, attn_class=MemEffAttention),
            num_register_tokens=num_register_tokens,
            **kwargs,
        )

    def dinov2_vittest14(*, pretrained=True, **kwargs):  # same signature as the official ones
        return hub._make_dinov2_model(arch_name="vit_test", img_size=70, pretrained=pretrained)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(vits, "vit_test", vit_test, raising=False)
        mp.setattr(hub, "dinov2_vittest14", dinov2_vittest14, raising=False)
        yield


def _moge_config(scale_head=True, dim=32):
    heads = dict(dim_in=[None] * 5, dim_res_blocks=[dim] * 5, resamplers=["bilinear"] * 4)
    cfg = dict(
        encoder=dict(backbone="dinov2_vittest14", intermediate_layers=2, dim_out=dim),
        neck=dict(
            dim_in=[dim + 2, 2, 2, 2, 2],
            dim_out=[None] * 5,
            dim_res_blocks=[dim] * 5,
            resamplers=["bilinear"] * 4,
            num_res_blocks=0,
        ),
        points_head=dict(dim_out=[None] * 4 + [3], num_res_blocks=0, **heads),
        mask_head=dict(dim_out=[None] * 4 + [1], num_res_blocks=0, **heads),
        remap_output="exp",
        num_tokens_range=[16, 30],
    )
    if scale_head:
        cfg["scale_head"] = dict(dims=[32, 16, 1])
    return cfg


def _plant(model, fov_deg=FOV):
    """Make the level-4 neck output (u, v, 0, ...) and the point head output
    ``(a u, a v, c + b u)``: with MoGe's ``exp`` remap the points are ``(a u z, a v z, z)``, a
    pinhole point map of horizontal FoV ``fov_deg`` and depth ``z = exp(c + b u)``."""
    aspect = W / H
    span_x = aspect / math.hypot(1, aspect)
    a = math.tan(math.radians(fov_deg) / 2) / span_x
    with torch.no_grad():
        for stack in (model.neck, model.points_head, model.mask_head):
            for res in stack.resamplers:  # no contribution from the coarser levels
                res[1].weight.zero_()
                res[1].bias.zero_()
        uv_in = model.neck.input_blocks[4]
        uv_in.weight.zero_()
        uv_in.bias.zero_()
        uv_in.weight[0, 0] = uv_in.weight[1, 1] = 1.0
        out = model.points_head.output_blocks[4]
        out.weight.zero_()
        out.weight[0, 0] = out.weight[1, 1] = a
        out.weight[2, 0] = B0
        out.bias[:] = torch.tensor([0.0, 0.0, C0])
        mask = model.mask_head.output_blocks[4]
        mask.weight.zero_()
        mask.bias.fill_(5.0)  # every pixel valid
        if hasattr(model, "scale_head"):
            model.scale_head[-1].weight.zero_()
            model.scale_head[-1].bias.fill_(math.log(S0))


def _planted_depth(metric=True):
    """The depth the planted model describes, at pixel centres (independent of MoGe)."""
    span_x = (W / H) / math.hypot(1, W / H)
    u = span_x * (2 * (np.arange(W) + 0.5) / W - 1)
    d = np.exp(C0 + B0 * u) * (S0 if metric else 1.0)
    return np.broadcast_to(d, (H, W))


def _save_moge(path, scale_head=True, cfg=None):
    from mirascene.depth.moge import import_moge_class

    torch.manual_seed(0)
    cfg = cfg or _moge_config(scale_head)
    model = import_moge_class("v2")(**cfg).eval()
    _plant(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model_config": cfg, "model": model.state_dict()}, path)
    return model


@pytest.fixture(scope="module")
def moge_metric(moge_backbone, tmp_path_factory):
    path = tmp_path_factory.mktemp("moge") / "metric" / "model.pt"
    return path, _save_moge(path, scale_head=True)


@pytest.mark.filterwarnings("ignore:In CPU autocast")
def test_moge_recovers_planted_camera_and_depth(moge_metric):
    path, model = moge_metric
    img = _image()
    dm = estimate_depth("moge", path.parent, img)  # a folder holding model.pt
    assert dm.depth.shape == dm.valid.shape == (H, W) and dm.valid.all()
    assert dm.metric and dm.source == f"moge:{path.parent}"
    k = make_camera(W, H, fov_deg=FOV).intrinsics
    np.testing.assert_allclose(dm.camera.intrinsics, k, rtol=1e-4)
    np.testing.assert_allclose(dm.depth, _planted_depth(), rtol=1e-4)
    pcm = dm.pcm
    np.testing.assert_array_equal(dm.depth[dm.valid], -pcm[..., 2][dm.valid])
    # MoGe's own point map (OpenCV frame) is our PCM in the OpenGL frame
    with torch.no_grad():
        ref = model.infer(torch.from_numpy(img).permute(2, 0, 1) / 255.0, use_fp16=False)
    cv = ref["points"].numpy()
    np.testing.assert_allclose(pcm, cv * np.array([1, -1, -1]), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(ref["depth"].numpy(), dm.depth, rtol=1e-6)


def test_moge_with_given_camera(moge_metric, tmp_path):
    path, _ = moge_metric
    dm = estimate_depth("moge", path, _image(1), fov_deg=FOV)
    np.testing.assert_allclose(dm.camera.intrinsics, make_camera(W, H, FOV).intrinsics)
    np.testing.assert_allclose(dm.depth, _planted_depth(), rtol=1e-4)
    k = make_camera(W, H, FOV).intrinsics
    np.save(tmp_path / "k.npy", k)
    dk = estimate_depth("moge", path, _image(1), intrinsics=tmp_path / "k.npy")
    np.testing.assert_allclose(dk.depth, dm.depth, rtol=1e-6)


def test_moge_relative_is_aligned_to_a_reference(moge_backbone, tmp_path):
    path = tmp_path / "rel.pt"
    _save_moge(path, scale_head=False)
    img = _image(2)
    rel = estimate_depth("moge", path, img, fov_deg=FOV)
    assert not rel.metric
    np.testing.assert_allclose(rel.depth, _planted_depth(metric=False), rtol=1e-4)
    sparse = np.zeros((H, W), bool)
    sparse[::5, ::4] = True  # sparse sensor depth
    ref_depth = np.where(sparse, 2.5 * rel.depth + 0.3, 0.0).astype(np.float32)
    ref = DepthMap(ref_depth, sparse, rel.camera, "sensor")
    depth, valid, fit = align_to_reference(rel.depth, rel.valid, ref)
    assert fit.scale == pytest.approx(2.5, rel=1e-5) and fit.shift == pytest.approx(0.3, abs=1e-5)
    assert valid.all()
    np.testing.assert_allclose(depth, 2.5 * rel.depth + 0.3, rtol=1e-5)
    out = estimate_depth("moge", path, img, reference=ref)  # camera taken from the reference
    assert out.metric and out.valid.all()
    np.testing.assert_allclose(out.depth, 2.5 * rel.depth + 0.3, rtol=1e-5)
    np.testing.assert_allclose(out.depth[sparse], ref_depth[sparse], rtol=1e-5)
    np.testing.assert_allclose(out.camera.intrinsics, rel.camera.intrinsics)


@pytest.mark.filterwarnings("ignore:In CPU autocast")
def test_moge_v1_checkpoint(moge_backbone, tmp_path):
    """A v1 config (``encoder`` is a backbone name): relative depth, planted camera recovered."""
    from mirascene.depth.moge import import_moge_class

    cfg = dict(
        encoder="dinov2_vittest14",
        intermediate_layers=2,
        dim_proj=32,
        dim_upsample=[32, 32, 32],
        last_conv_channels=32,
        remap_output="exp",
        num_tokens_range=[16, 30],
    )
    torch.manual_seed(0)
    model = import_moge_class("v1")(**cfg).eval()
    _plant_v1(model)
    torch.save({"model_config": cfg, "model": model.state_dict()}, tmp_path / "v1.pt")
    img = _image(6)
    dm = estimate_depth("moge", tmp_path / "v1.pt", img)
    assert not dm.metric and dm.valid.all()
    np.testing.assert_allclose(dm.camera.intrinsics, make_camera(W, H, FOV).intrinsics, rtol=1e-4)
    np.testing.assert_allclose(dm.depth, _planted_depth(metric=False), rtol=1e-4)
    with torch.no_grad():
        ref = model.infer(torch.from_numpy(img).permute(2, 0, 1) / 255.0, use_fp16=False)
    np.testing.assert_allclose(dm.depth, ref["depth"].numpy(), rtol=1e-6)


def _plant_v1(model, fov_deg=FOV):
    """v1's output blocks see the image-resolution uv map: conv1 passes ``(u, -u, v, -v)``
    through its ReLU, conv2 forms ``(a u, a v, c + b u)`` as in :func:`_plant`; mask all on."""
    aspect = W / H
    a = math.tan(math.radians(fov_deg) / 2) / (aspect / math.hypot(1, aspect))
    points, mask = model.head.output_block
    with torch.no_grad():
        conv1, conv2 = points[0], points[-1]
        conv1.weight.zero_()
        conv1.bias.zero_()
        for ch, (src, sign) in enumerate(((-2, 1), (-2, -1), (-1, 1), (-1, -1))):
            conv1.weight[ch, src, 1, 1] = sign  # centre tap: u, -u, v, -v
        conv2.weight.zero_()
        conv2.weight[0, 0, 0, 0], conv2.weight[0, 1, 0, 0] = a, -a
        conv2.weight[1, 2, 0, 0], conv2.weight[1, 3, 0, 0] = a, -a
        conv2.weight[2, 0, 0, 0], conv2.weight[2, 1, 0, 0] = B0, -B0
        conv2.bias[:] = torch.tensor([0.0, 0.0, C0])
        mask[-1].weight.zero_()
        mask[-1].bias.fill_(5.0)


def test_moge_never_touches_the_network(moge_backbone, tmp_path, monkeypatch):
    import huggingface_hub
    import moge.model.v2

    def refuse(*args, **kwargs):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", refuse)
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", refuse)
    monkeypatch.setattr(moge.model.v2, "hf_hub_download", refuse)
    _save_moge(tmp_path / "m.pt")
    from mirascene.depth.moge import load_moge

    assert load_moge(tmp_path / "m.pt").mirascene_version == "v2"


def test_moge_safetensors_with_config(moge_metric, tmp_path):
    import json

    from safetensors.torch import save_file

    _, model = moge_metric
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, tmp_path / "model.safetensors")
    (tmp_path / "config.json").write_text(json.dumps(_moge_config()))
    dm = estimate_depth("moge", tmp_path, _image(), fov_deg=FOV)
    np.testing.assert_allclose(dm.depth, _planted_depth(), rtol=1e-4)


def test_moge_errors_name_the_path(moge_metric, tmp_path):
    path, model = moge_metric
    with pytest.raises(ValueError, match=r"nowhere: moge weights not found"):
        estimate_depth("moge", tmp_path / "nowhere", _image())
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"empty: no MoGe weights file"):
        estimate_depth("moge", tmp_path / "empty", _image())
    bad = tmp_path / "bad" / "model.pt"
    bad.parent.mkdir()
    bad.write_bytes(path.read_bytes()[:4000])  # truncated download
    with pytest.raises(ValueError, match=r"bad/model\.pt: not a readable MoGe checkpoint"):
        estimate_depth("moge", bad.parent, _image())
    plain = tmp_path / "plain.pt"
    torch.save(model.state_dict(), plain)
    with pytest.raises(ValueError, match=r"plain\.pt: not a MoGe checkpoint"):
        estimate_depth("moge", plain, _image())
    wrong = tmp_path / "wrong.pt"
    cfg = _moge_config()
    cfg["encoder"]["dim_out"] = 16
    torch.save({"model_config": cfg, "model": model.state_dict()}, wrong)
    with pytest.raises(ValueError, match=r"wrong\.pt: weights do not match its model_config"):
        estimate_depth("moge", wrong, _image())
    partial = tmp_path / "partial.pt"
    state = {k: v for k, v in model.state_dict().items() if not k.startswith("mask_head")}
    torch.save({"model_config": _moge_config(), "model": state}, partial)
    with pytest.raises(ValueError, match=r"partial\.pt: .*parameters missing"):
        estimate_depth("moge", partial, _image())
    with pytest.raises(ValueError, match=r"uint8"):
        estimate_depth("moge", path, _image().astype(np.float32))


# ------------------------------------------------------------------------------ Depth Anything


def _save_da(folder, metric=False, seed=0):
    import json

    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

    backbone = Dinov2Config(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        patch_size=14,
        image_size=56,
        out_indices=[1, 2],
        reshape_hidden_states=False,
    )
    extra = dict(depth_estimation_type="metric", max_depth=10) if metric else {}
    config = DepthAnythingConfig(
        backbone_config=backbone,
        reassemble_hidden_size=32,
        neck_hidden_sizes=[16, 32],
        reassemble_factors=[2, 1],
        fusion_hidden_size=16,
        head_hidden_size=8,
        initializer_range=0.05 if metric else 0.2,  # 0.02 gives a near-constant output
        **extra,
    )
    torch.manual_seed(seed)
    model = DepthAnythingForDepthEstimation(config).eval()
    with torch.no_grad():
        model.head.conv3.bias.fill_(1.0)  # mostly positive through the final ReLU
    model.save_pretrained(folder)
    prep = {"size": {"height": 56, "width": 56}, "ensure_multiple_of": 14}
    (folder / "preprocessor_config.json").write_text(json.dumps(prep))
    return folder


@pytest.fixture(scope="module")
def da_relative(tmp_path_factory):
    pytest.importorskip("transformers")
    return _save_da(tmp_path_factory.mktemp("da") / "relative")


def _direct_da(folder, img):
    """The model run by hand on the same preprocessed tensor, resized like the wrapper says."""
    from transformers import DepthAnythingForDepthEstimation

    from mirascene.depth.depth_anything import Preprocessing, preprocess

    model = DepthAnythingForDepthEstimation.from_pretrained(folder, local_files_only=True).eval()
    x = preprocess(img, Preprocessing(height=56, width=56))
    with torch.no_grad():
        raw = model(pixel_values=x).predicted_depth
    return F.interpolate(raw[:, None], (H, W), mode="bilinear", align_corners=False)[0, 0].numpy()


def test_depth_anything_preprocessing():
    from mirascene.depth.depth_anything import (
        IMAGENET_MEAN,
        IMAGENET_STD,
        Preprocessing,
        preprocess,
    )

    prep = Preprocessing(height=56, width=56)
    assert prep.network_size(56, 70) == (56, 70)
    assert prep.network_size(100, 50) == (112, 56)  # both sides >= 56, multiples of 14
    assert Preprocessing().network_size(480, 640) == (518, 686)
    x = preprocess(np.full((30, 40, 3), 128, np.uint8), prep)
    assert x.shape == (1, 3, 56, 70)
    want = (128 / 255 - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
    np.testing.assert_allclose(x[0, :, 10, 10].numpy(), want, rtol=1e-5)


def test_depth_anything_matches_the_model(da_relative):
    img = _image(3)
    dm = estimate_depth("depth-anything", da_relative, img, fov_deg=FOV)
    assert dm.depth.shape == (H, W) and not dm.metric
    assert dm.source == f"depth-anything:{da_relative}"
    np.testing.assert_allclose(dm.camera.intrinsics, make_camera(W, H, FOV).intrinsics)
    raw = _direct_da(da_relative, img)
    np.testing.assert_array_equal(dm.valid, raw > 0)
    np.testing.assert_allclose(1.0 / dm.depth[dm.valid], raw[dm.valid], rtol=1e-5)
    np.testing.assert_array_equal(dm.depth[dm.valid], -dm.pcm[..., 2][dm.valid])


def test_depth_anything_needs_a_camera(da_relative):
    with pytest.raises(ValueError, match="Depth Anything predicts no camera: give fov_deg"):
        estimate_depth("depth-anything", da_relative, _image())


def test_depth_anything_disparity_alignment(da_relative):
    img = _image(4)
    raw = _direct_da(da_relative, img)
    cam = make_camera(W, H, FOV)
    sparse = np.zeros((H, W), bool)
    sparse[1::6, ::5] = True
    sparse &= raw > 0
    ref_depth = np.where(sparse, 1.0 / (2.5 * raw + 0.3), 0.0).astype(np.float32)
    ref = DepthMap(ref_depth, sparse, cam, "sensor")
    _, _, fit = align_to_reference(raw, raw > 0, ref, disparity=True)
    assert fit.scale == pytest.approx(2.5, rel=1e-4) and fit.shift == pytest.approx(0.3, abs=1e-4)
    dm = estimate_depth("depth-anything", da_relative, img, reference=ref)
    assert dm.metric
    np.testing.assert_allclose(dm.depth[dm.valid], 1.0 / (2.5 * raw + 0.3)[dm.valid], rtol=1e-4)
    np.testing.assert_allclose(dm.depth[sparse], ref_depth[sparse], rtol=1e-4)


def test_depth_anything_metric_checkpoint(tmp_path):
    pytest.importorskip("transformers")
    folder = _save_da(tmp_path / "metric", metric=True)
    img = _image(5)
    dm = estimate_depth("depth-anything", folder, img, fov_deg=FOV)
    assert dm.metric
    raw = _direct_da(folder, img)
    assert (raw > 0).all() and (raw < 10).all()  # sigmoid * max_depth
    np.testing.assert_allclose(dm.depth, raw, rtol=1e-5)


def test_depth_anything_errors_name_the_path(da_relative, tmp_path):
    import json
    import shutil

    with pytest.raises(ValueError, match=r"nowhere: depth-anything weights not found"):
        estimate_depth("depth-anything", tmp_path / "nowhere", _image(), fov_deg=FOV)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"empty: no config\.json"):
        estimate_depth("depth-anything", tmp_path / "empty", _image(), fov_deg=FOV)
    shutil.copy(da_relative / "config.json", tmp_path / "empty")
    with pytest.raises(ValueError, match=r"empty: no weights file"):
        estimate_depth("depth-anything", tmp_path / "empty", _image(), fov_deg=FOV)
    bad = tmp_path / "bad"
    shutil.copytree(da_relative, bad)
    (bad / "model.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match=r"bad/model\.safetensors: cannot load the weights"):
        estimate_depth("depth-anything", bad, _image(), fov_deg=FOV)
    wrong = tmp_path / "wrong"
    shutil.copytree(da_relative, wrong)
    cfg = json.loads((wrong / "config.json").read_text())
    cfg["fusion_hidden_size"] = 32
    (wrong / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"wrong: weights do not match config\.json"):
        estimate_depth("depth-anything", wrong, _image(), fov_deg=FOV)
    cfg["model_type"] = "dpt"
    (wrong / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"model_type is 'dpt'"):
        estimate_depth("depth-anything", wrong, _image(), fov_deg=FOV)
    with pytest.raises(ValueError, match=r"unknown monocular model 'midas'"):
        estimate_depth("midas", da_relative, _image(), fov_deg=FOV)
