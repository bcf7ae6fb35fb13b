"""The geometry-layout co-generation model: sparse-structure VAE (:mod:`.vae`), the
Mixture-of-Transformers DiT (:mod:`.mot`) with its layout streams (:mod:`.layouts`), image
encoders (:mod:`.encoders`), positional embeddings (:mod:`.embeddings`), rectified flow and the
guided Euler sampler (:mod:`.flow`), configs and presets (:mod:`.config`)."""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "config": (
            "EncoderConfig",
            "FlowConfig",
            "LayoutConfig",
            "ModelConfig",
            "TransformerConfig",
            "VAEConfig",
            "paper",
            "preset",
            "tiny",
        ),
        "encoders": (
            "ConvEncoder",
            "Dinov2Encoder",
            "build_encoder",
        ),
        "flow": (
            "FlowLoss",
            "Sample",
            "condition_dropout",
            "drop_geometry_conditions",
            "euler",
            "flow_loss",
            "guided_velocity",
            "sample",
            "timesteps",
        ),
        "layouts": (
            "CCMLayout",
            "CoordCubeLayout",
            "RawLayout",
        ),
        "mot": (
            "CoGenModel",
            "Conditions",
            "MoTOutput",
            "MoTTransformer",
            "TokenPositions",
        ),
        "vae": (
            "LatentDistribution",
            "SparseStructureVAE",
            "VAELoss",
            "vae_loss",
        ),
    },
)
