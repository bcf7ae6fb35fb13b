"""Configurations of the co-generation model and its presets (paper, Appendix "Architecture and
Image Conditioning", "Training Settings", "Details of Layout Representations").

Each field carries a docstring (the string literal below it, read by
:func:`mirascene.config.field_docs`). :class:`ModelConfig` bundles the parts; :func:`paper` and
:func:`tiny` build it. ``paper`` holds the paper's sizes (24 layers, width 1024, 16 heads, CCM
296 / patch 8, occupancy 64^3, latent 16^3 x 8, DINOv2 ViT-L/14 at 518 px); ``tiny`` keeps every
mechanism at sizes that train on two CPU cores. Configs serialise to plain dicts
(:func:`config_to_dict`) and back (:func:`config_from_dict`) for ``config.json``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field

from mirascene.config import check_preset, require

LAYOUTS = ("ccm", "raw", "coord_cube")
"""Layout streams: ``ccm`` (the paper's), ``raw`` (8 pose tokens), ``coord_cube`` (scene-space
positions of a canonical grid)."""


@dataclass(frozen=True)
class VAEConfig:
    """The sparse-structure VAE: occupancy ``N^3`` <-> latent ``(N / 2^(L-1))^3 x C``."""

    resolution: int = 64
    """``N``: side of the binary occupancy grid."""
    latent_channels: int = 8
    """``C``: channels of the latent grid."""
    channels: tuple[int, ...] = (32, 128, 512)
    """Encoder widths, one per resolution level (each level after the first halves the grid);
    the decoder uses them reversed."""
    res_blocks: int = 2
    """Residual blocks per resolution level."""
    middle_blocks: int = 2
    """Residual blocks at the latent resolution."""
    dice_weight: float = 1.0
    """Weight of the soft Dice term of the reconstruction loss (BCE has weight 1)."""
    kl_weight: float = 1e-3
    """Weight of the KL term (mean over latent elements)."""

    def __post_init__(self) -> None:
        require(self, "channels", len(self.channels) >= 1, "needs at least one level")
        require(self, "channels", all(c >= 1 for c in self.channels), "must be >= 1")
        step = 2 ** (len(self.channels) - 1)
        require(self, "resolution", self.resolution % step == 0, f"must be divisible by {step}")
        require(self, "latent_channels", self.latent_channels >= 1, "must be >= 1")
        require(self, "res_blocks", self.res_blocks >= 0, "must be >= 0")
        require(self, "middle_blocks", self.middle_blocks >= 0, "must be >= 0")
        require(self, "kl_weight", self.kl_weight >= 0, "must be >= 0")
        require(self, "dice_weight", self.dice_weight >= 0, "must be >= 0")

    @property
    def latent_resolution(self) -> int:
        """``D``: side of the latent grid."""
        return self.resolution // 2 ** (len(self.channels) - 1)


@dataclass(frozen=True)
class EncoderConfig:
    """The image encoder whose patch tokens condition both streams."""

    kind: str = "dinov2"
    """``dinov2`` (``transformers.Dinov2Model``, weights from a local folder only) or ``conv``
    (a small trainable patch encoder for ``tiny``)."""
    image_size: int = 518
    """Every conditioning image (full view, mask, crop, crop mask) is resized to this square."""
    patch_size: int = 14
    """Patch side; ``(image_size / patch_size)^2`` tokens per image."""
    hidden_size: int = 1024
    """Width of the encoder's tokens (the cross-attention key/value dimension)."""
    layers: int = 24
    """Transformer layers (``dinov2``) or residual conv blocks (``conv``)."""
    heads: int = 16
    """Attention heads (``dinov2`` only)."""
    freeze: bool = True
    """Keep the encoder's weights fixed (features are computed without gradients)."""

    def __post_init__(self) -> None:
        require(self, "kind", self.kind in ("dinov2", "conv"), "must be 'dinov2' or 'conv'")
        require(self, "patch_size", self.patch_size >= 1, "must be >= 1")
        require(
            self, "image_size", self.image_size % self.patch_size == 0, "must divide by patch_size"
        )
        require(self, "hidden_size", self.hidden_size >= 1, "must be >= 1")
        require(self, "layers", self.layers >= 0, "must be >= 0")
        if self.kind == "dinov2":
            require(self, "heads", self.hidden_size % self.heads == 0, "must divide hidden_size")

    @property
    def tokens_per_image(self) -> int:
        return (self.image_size // self.patch_size) ** 2


@dataclass(frozen=True)
class LayoutConfig:
    """The layout stream and how its targets are normalised."""

    kind: str = "ccm"
    """``ccm``, ``raw`` or ``coord_cube``."""
    ccm_resolution: int = 296
    """``R``: the CCM (and the crop concatenated with it) is ``R x R``."""
    ccm_patch: int = 8
    """Patch of the strided convolution that tokenises the CCM (``(R / p)^2`` tokens)."""
    coord_cube_resolution: int = 32
    """``G``: the Coord Cube predicts the scene-space positions of a ``G^3`` canonical grid."""
    coord_cube_patch: int = 2
    """3D patch of the Coord Cube stream (``(G / p)^3`` tokens)."""
    raw_tokens: int = 8
    """Tokens of the Raw stream, one per pose scalar ``(s, q_w, q_x, q_y, q_z, t_x, t_y, t_z)``."""
    ccm_point_map: bool = False
    """CCM only: concatenate the crop's point map, centred and scaled on its masked pixels
    (:func:`mirascene.model.layouts.normalized_point_map`, 3 channels), to the pixels the CCM
    stream tokenises beside the crop RGB and mask: the geometry cue of the input depth, pixel
    aligned (``tiny``; the paper's CCM model sees the RGB crop only)."""
    point_map_patch: int = 8
    """Raw / Coord Cube only: patch of the convolution that turns the crop's point map into
    extra layout condition tokens (the geometry cue the paper gives the baselines)."""
    ccm_scale: float = 2.0
    """CCM target ``x0 = ccm_scale * C``: canonical ``[-0.5, 0.5]`` becomes ``[-1, 1]``."""
    scene_scale: float = 4.0
    """Scene-space lengths (translations, Coord Cube points, point-map inputs) are divided by
    this; the Raw scale enters as ``log s``."""
    align_alpha: float = 0.02
    """CCM only: the RANSAC inlier tolerance (``AlignConfig.alpha``, a share of the camera
    points' extent) that the pipeline and the training-time validation use for this model's
    CCMs unless told otherwise. The paper's 0.02 suits its CCMs; a coarser model's call for a
    wider one (the shipped ``tiny`` checkpoint's was chosen on validation views of its seen
    families, docs/training-notes.md 12)."""

    def __post_init__(self) -> None:
        require(self, "kind", self.kind in LAYOUTS, f"must be one of {LAYOUTS}")
        require(self, "align_alpha", 0 < self.align_alpha < float("inf"), "must be > 0")
        require(self, "ccm_patch", self.ccm_patch >= 1, "must be >= 1")
        require(
            self,
            "ccm_resolution",
            self.ccm_resolution % self.ccm_patch == 0,
            "must divide by patch",
        )
        require(self, "coord_cube_patch", self.coord_cube_patch >= 1, "must be >= 1")
        require(
            self,
            "coord_cube_resolution",
            self.coord_cube_resolution % self.coord_cube_patch == 0,
            "must divide by coord_cube_patch",
        )
        require(self, "raw_tokens", self.raw_tokens == 8, "must be 8 (s, q, t)")
        require(
            self,
            "point_map_patch",
            self.point_map_patch >= 1 and self.ccm_resolution % self.point_map_patch == 0,
            "must be >= 1 and divide ccm_resolution",
        )
        require(self, "ccm_scale", self.ccm_scale > 0, "must be > 0")
        require(self, "scene_scale", self.scene_scale > 0, "must be > 0")


@dataclass(frozen=True)
class TransformerConfig:
    """The Mixture-of-Transformers DiT shared by the geometry and layout experts."""

    width: int = 1024
    """Token width of both streams."""
    depth: int = 24
    """Number of MoT blocks."""
    heads: int = 16
    """Attention heads (self- and cross-attention)."""
    mlp_ratio: float = 4.0
    """MLP hidden width over ``width``."""
    geometry_patch: int = 1
    """3D patch of the latent grid (``(D / p)^3`` geometry tokens)."""
    position_embedding: str = "sincos"
    """``sincos``: absolute 3D sin-cos added to the tokens (as the release); ``rope``: 3D rotary
    embedding of queries and keys in the joint self-attention."""
    z_layout: float = 0.0
    """The layout plane ``z = z_layout`` of the shared 3D positional basis."""
    joint_attention: bool = True
    """``False``: each stream attends only to itself (the ablation "w/o joint attention")."""
    shared_pe: bool = True
    """``False``: layout tokens get a plain embedding of their own grid (2D for the CCM) instead
    of positions in the shared 3D basis (the ablation "w/o shared PE")."""
    qk_norm: bool = True
    """Per-head RMS normalisation of queries and keys."""
    rope_theta: float = 10000.0
    """Base of the rotary (and sin-cos) frequencies."""
    timestep_scale: float = 1000.0
    """The flow time ``t in [0, 1]`` is embedded as ``timestep_scale * t``."""
    frequency_dim: int = 256
    """Width of the sinusoidal timestep features fed to the timestep MLP."""

    def __post_init__(self) -> None:
        require(self, "heads", self.heads >= 1 and self.width % self.heads == 0, "must divide")
        require(self, "width", (self.width // self.heads) % 2 == 0, "head width must be even")
        require(self, "depth", self.depth >= 1, "must be >= 1")
        require(self, "mlp_ratio", self.mlp_ratio > 0, "must be > 0")
        require(self, "geometry_patch", self.geometry_patch >= 1, "must be >= 1")
        ok = self.position_embedding in ("sincos", "rope")
        require(self, "position_embedding", ok, "must be 'sincos' or 'rope'")
        require(self, "frequency_dim", self.frequency_dim % 2 == 0, "must be even")
        if self.position_embedding == "rope":
            require(self, "width", self.width // self.heads >= 6, "head width must be >= 6")

    @property
    def head_dim(self) -> int:
        return self.width // self.heads


@dataclass(frozen=True)
class FlowConfig:
    """Rectified flow training and sampling (paper, Appendix "Rectified Flow Background")."""

    logit_mean: float = 0.0
    """Mean of the logit-normal timestep density: ``t = sigmoid(m + s * n)``, ``n ~ N(0, 1)``."""
    logit_std: float = 1.0
    """Standard deviation ``s`` of the logit-normal timestep density."""
    geometry_weight: float = 1.0
    """``lambda_1`` of ``L = lambda_1 L_geo + lambda_2 L_layout``."""
    layout_weight: float = 1.0
    """``lambda_2``."""
    condition_dropout: float = 0.1
    """Training: probability that a sample's geometry conditions are zeroed (for CFG)."""
    steps: int = 30
    """Euler steps of the sampler."""
    guidance_scale: float = 3.0
    """Classifier-free guidance scale of the geometry stream (the layout stream takes the
    conditional prediction)."""
    shift: float = 1.0
    """Time shift of the sampling grid, ``t' = shift t / (1 + (shift - 1) t)``; 1 is uniform."""
    layout_temperature: float = 1.0
    """Sampling: the layout stream starts from ``tau eps`` instead of ``eps``; ``tau < 1``
    trades the CCM sample's spread for a lower per-pixel variance (0: one deterministic CCM per
    geometry sample); 1 is the paper's sampler."""

    def __post_init__(self) -> None:
        require(self, "logit_std", self.logit_std > 0, "must be > 0")
        require(self, "layout_temperature", self.layout_temperature >= 0, "must be >= 0")
        require(self, "condition_dropout", 0 <= self.condition_dropout <= 1, "must be in [0, 1]")
        require(self, "steps", self.steps >= 1, "must be >= 1")
        require(self, "shift", self.shift > 0, "must be > 0")
        require(self, "geometry_weight", self.geometry_weight >= 0, "must be >= 0")
        require(self, "layout_weight", self.layout_weight >= 0, "must be >= 0")


@dataclass(frozen=True)
class ModelConfig:
    """Everything the co-generation model needs; saved as its ``config.json``."""

    vae: VAEConfig = field(default_factory=VAEConfig)
    """The sparse-structure VAE whose latent the geometry stream denoises."""
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    """Image encoder of the conditions."""
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    """The layout stream."""
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    """The MoT DiT."""
    flow: FlowConfig = field(default_factory=FlowConfig)
    """Training objective and sampler defaults."""

    def __post_init__(self) -> None:
        d, p = self.vae.latent_resolution, self.transformer.geometry_patch
        require(self, "transformer", d % p == 0, f"geometry_patch must divide the latent side {d}")


def paper(layout: str = "ccm") -> ModelConfig:
    """The paper's sizes (Appendix "Architecture and Image Conditioning"): 24 x 1024 x 16 MoT,
    CCM 296 / patch 8, occupancy 64^3 -> latent 16^3 x 8 (patch 1: 4096 geometry tokens),
    DINOv2 ViT-L/14 at 518 px, 30 Euler steps, CFG 3.0."""
    return ModelConfig(layout=LayoutConfig(kind=layout))


def tiny(layout: str = "ccm") -> ModelConfig:
    """Every mechanism at CPU size: occupancy 32^3 -> latent 8^3 x 8 (patch 2: 64 tokens), CCM
    32 / patch 4 (64 tokens), Coord Cube 32^3 / patch 4 (512 tokens), 4 x 128 x 4 MoT, a conv
    encoder at 64 px (64 tokens per image, width 64), and the crop's normalised point map as
    pixel-aligned input of the CCM stream (``ccm_point_map``).

    A CCM patch carries ``p^2 x 7`` input values (noisy CCM, crop RGB, crop mask) and ``p^2 x 3``
    output values; both must fit through the width, or the stream cannot pass the noise of
    ``x_t`` through and its samples keep pixel noise (patch 8 at width 128 did: 448 -> 128)."""
    return ModelConfig(
        vae=VAEConfig(resolution=32, channels=(16, 32, 64), res_blocks=1, middle_blocks=1),
        encoder=EncoderConfig(
            kind="conv", image_size=64, patch_size=8, hidden_size=64, layers=2, freeze=False
        ),
        layout=LayoutConfig(
            kind=layout, ccm_resolution=32, ccm_patch=4, coord_cube_patch=4, ccm_point_map=True
        ),
        transformer=TransformerConfig(width=128, depth=4, heads=4, geometry_patch=2),
        flow=FlowConfig(steps=10),
    )


def preset(name: str = "paper", layout: str = "ccm") -> ModelConfig:
    """:func:`paper` or :func:`tiny` by name."""
    check_preset(name)
    return tiny(layout) if name == "tiny" else paper(layout)


def config_to_dict(config: object) -> dict:
    """A (nested) config dataclass as a JSON-ready dict (tuples become lists)."""
    return dataclasses.asdict(config)  # type: ignore[arg-type]


def config_from_dict(cls: type, data: dict, where: str = ""):
    """Rebuild dataclass ``cls`` from :func:`config_to_dict` output; unknown keys are an error,
    missing keys take the field default.

    Every value is checked against its field's type before the config is built (``int`` not
    ``bool``, ``float`` or an ``int``, ``str``, ``bool``, a ``Literal``'s choices, a list for a
    ``tuple``, an object for a nested config, ``None`` only where the type allows it), so that a
    damaged ``config.json`` is a one-line ``ValueError`` naming the field (``where`` prefixes
    its path, e.g. ``config.transformer``), never a ``TypeError`` from deep inside a model.
    """
    where = where or cls.__name__
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object of {cls.__name__} fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{where}: unknown config keys {sorted(unknown)}")
    kwargs = {name: _checked(hints[name], value, f"{where}.{name}") for name, value in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as err:  # a type this check does not know; still one line
        raise ValueError(f"{where}: {err}") from None


def _checked(kind, value, where: str):
    """``value`` as field type ``kind`` (see :func:`config_from_dict`), else a ``ValueError``."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return _checked(rest[0], value, where)
        return value
    if dataclasses.is_dataclass(kind):
        return config_from_dict(kind, value, where)
    if origin is typing.Literal:
        if value not in args or isinstance(value, bool) != isinstance(args[0], bool):
            raise ValueError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_checked(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(value) != len(args):
            raise ValueError(f"{where}: expected {len(args)} values, got {value!r}")
        kinds = args or (object,) * len(value)
        return tuple(_checked(t, v, f"{where}[{i}]") for i, (t, v) in enumerate(zip(kinds, value)))
    expected = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    if kind not in expected:
        return value
    ok = isinstance(value, kind) and (kind is bool or not isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not ok:
        raise ValueError(f"{where}: expected {expected[kind]}, got {value!r}")
    return value


__all__ = [
    "LAYOUTS",
    "EncoderConfig",
    "FlowConfig",
    "LayoutConfig",
    "ModelConfig",
    "TransformerConfig",
    "VAEConfig",
    "config_from_dict",
    "config_to_dict",
    "paper",
    "preset",
    "tiny",
]
