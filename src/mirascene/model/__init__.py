"""The geometry-layout co-generation model: sparse-structure VAE (:mod:`.vae`), the
Mixture-of-Transformers DiT (:mod:`.mot`) with its layout streams (:mod:`.layouts`), image
encoders (:mod:`.encoders`), positional embeddings (:mod:`.embeddings`), rectified flow and the
guided Euler sampler (:mod:`.flow`), configs and presets (:mod:`.config`)."""

from mirascene.model.config import (
    EncoderConfig,
    FlowConfig,
    LayoutConfig,
    ModelConfig,
    TransformerConfig,
    VAEConfig,
    paper,
    preset,
    tiny,
)
from mirascene.model.encoders import ConvEncoder, Dinov2Encoder, build_encoder
from mirascene.model.flow import (
    FlowLoss,
    Sample,
    condition_dropout,
    drop_geometry_conditions,
    euler,
    flow_loss,
    guided_velocity,
    sample,
    timesteps,
)
from mirascene.model.layouts import CCMLayout, CoordCubeLayout, RawLayout
from mirascene.model.mot import CoGenModel, Conditions, MoTOutput, MoTTransformer, TokenPositions
from mirascene.model.vae import LatentDistribution, SparseStructureVAE, VAELoss, vae_loss

__all__ = [
    "CCMLayout",
    "CoGenModel",
    "Conditions",
    "ConvEncoder",
    "CoordCubeLayout",
    "Dinov2Encoder",
    "EncoderConfig",
    "FlowConfig",
    "FlowLoss",
    "LatentDistribution",
    "LayoutConfig",
    "MoTOutput",
    "MoTTransformer",
    "ModelConfig",
    "RawLayout",
    "Sample",
    "SparseStructureVAE",
    "TokenPositions",
    "TransformerConfig",
    "VAEConfig",
    "VAELoss",
    "build_encoder",
    "condition_dropout",
    "drop_geometry_conditions",
    "euler",
    "flow_loss",
    "guided_velocity",
    "paper",
    "preset",
    "sample",
    "timesteps",
    "tiny",
    "vae_loss",
]
