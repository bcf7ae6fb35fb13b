"""``mira-scene train``: one training stage into a run directory (paper, Sec. "Training
Pipeline", Appendix "Training Settings").

mira-scene train --preset tiny --stage vae      --data DATA --out runs/vae
mira-scene train --preset tiny --stage pretrain --data DATA --out runs/pre --vae runs/vae
mira-scene train --preset tiny --stage finetune --data SCENES --out runs/ft --init runs/pre
mira-scene train ... --out RUN --resume [--steps N]
mira-scene train --preset paper --stage pretrain ... --dinov2 weights/dinov2-large

``--dinov2 DIR`` loads pretrained DINOv2 weights (a local ``transformers`` folder: config.json +
model.safetensors, e.g. a ``facebook/dinov2-large`` snapshot; never downloaded) into the frozen
encoder before training; the run's ``model.safetensors`` then carries them to fine-tuning
(``--init``) and inference. It must match the preset's encoder (``paper``: ViT-L/14 at 518 px).

Under torchrun (DistributedDataParallel, gloo on CPU, NCCL on CUDA)::

    torchrun --standalone --nproc_per_node 2 -m mirascene.cli train --preset tiny ...

Every TrainConfig field is an option (``--steps``, ``--batch-size``, ``--lr`` ...) overriding
the preset; with ``--resume`` they override the run's saved config instead.

The paper's ablations are model-config switches, written into the run's ``config.json`` (and so
into every checkpoint made from it): ``--layout ccm|raw|coord_cube`` (a TrainConfig field, it
picks the model's layout stream), ``--no-joint-attention`` (each stream attends only to itself),
``--no-shared-pe`` (layout tokens on their own grid), ``--position-embedding sincos|rope`` and
``--no-ccm-point-map`` (the CCM stream without the crop's point map; ``tiny`` has it); so are the
flow's training time density and loss weights (``--logit-mean``, ``--logit-std``,
``--geometry-weight``, ``--layout-weight``). A run
started with ``--init`` takes these from the init run unless given; a resumed run keeps its own
and refuses a switch that differs.
"""

from __future__ import annotations

import argparse
import dataclasses

from mirascene.cli.arguments import (
    add_config_arguments,
    add_device_argument,
    config_from_args,
    resolve_device,
)
from mirascene.config import PRESETS


def register(sub) -> None:
    from mirascene.train.config import TrainConfig

    p = sub.add_parser(
        "train",
        help="train the VAE or the co-generation model (pretrain / finetune)",
        description="Train one stage (vae | pretrain | finetune) into a run directory.",
    )
    p.add_argument("--preset", choices=PRESETS, default="paper", help="(default: paper)")
    p.add_argument("--data", required=True, metavar="DIR", help="training data directory")
    p.add_argument("--out", required=True, metavar="RUN", help="run directory to write")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--init", metavar="RUN", help="initialise the model from this run / folder")
    p.add_argument("--vae", metavar="RUN", help="the frozen VAE (a vae run) of pretrain/finetune")
    p.add_argument(
        "--dinov2",
        metavar="DIR",
        help="pretrained DINOv2 weights for the encoder (local transformers folder, not --init)",
    )
    p.add_argument("--val-data", metavar="DIR", help="validation data (default: --data)")
    p.add_argument("--families", nargs="+", metavar="F", help="train on these families only")
    p.add_argument("--exclude-families", nargs="+", default=[], metavar="F", help="hold these out")
    p.add_argument("--val-families", nargs="+", metavar="F", help="validate on these only")
    add_device_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_arguments(p, TrainConfig, "training settings (override the preset)")
    _add_model_switch_arguments(p)
    p.set_defaults(run=run)


MODEL_SWITCHES = {
    "joint_attention": "transformer",
    "shared_pe": "transformer",
    "position_embedding": "transformer",
    "ccm_point_map": "layout",
    "logit_mean": "flow",
    "logit_std": "flow",
    "geometry_weight": "flow",
    "layout_weight": "flow",
}
"""The model-config fields that ``mira-scene train`` sets (field -> part of
:class:`mirascene.model.config.ModelConfig`): the paper's ablations, and the flow's training
time density and loss weights; ``--layout`` is a TrainConfig field."""


def _add_model_switch_arguments(parser: argparse.ArgumentParser) -> None:
    from mirascene.config import field_docs
    from mirascene.model.config import FlowConfig, LayoutConfig, TransformerConfig

    group = parser.add_argument_group("model switches (written into the run's config.json)")
    docs = field_docs(TransformerConfig) | field_docs(LayoutConfig) | field_docs(FlowConfig)
    for name, part in MODEL_SWITCHES.items():
        flag, text = "--" + name.replace("_", "-"), docs[name].replace("%", "%%")
        if name == "position_embedding":
            group.add_argument(flag, choices=("sincos", "rope"), help=f"{text} (default: preset)")
        elif part == "flow":
            group.add_argument(flag, type=float, metavar="X", help=f"{text} (default: preset)")
        else:
            action = argparse.BooleanOptionalAction
            group.add_argument(flag, action=action, help=f"{text} (default: preset)")


def with_model_switches(model_config, args: argparse.Namespace, base=None):
    """``model_config`` with the model switches of ``args`` set (those not given come from
    ``base``, e.g. the ``--init`` run's config, else stay as they are)."""
    parts = {"transformer": {}, "layout": {}, "flow": {}}
    for name, part in MODEL_SWITCHES.items():
        value = getattr(args, name, None)
        if value is None and base is not None:
            value = getattr(getattr(base, part), name)
        if value is not None:
            parts[part][name] = value
    return dataclasses.replace(
        model_config,
        transformer=dataclasses.replace(model_config.transformer, **parts["transformer"]),
        layout=dataclasses.replace(model_config.layout, **parts["layout"]),
        flow=dataclasses.replace(model_config.flow, **parts["flow"]),
    )


def _configs(args: argparse.Namespace):
    """The train and model configs: the preset's, or the run's own with ``--resume``."""
    from mirascene.model.config import ModelConfig, VAEConfig, config_from_dict, preset
    from mirascene.train import checkpoint as ckpt
    from mirascene.train.config import TrainConfig, train_preset

    if not args.resume:
        base = train_preset(args.preset, args.stage or "pretrain", args.layout or "ccm")
        train_config = config_from_args(base, args)
        model_config = preset(args.preset, train_config.layout)
        init = None
        if args.init and train_config.stage != "vae":
            init = ckpt.model_config_of(args.init, ModelConfig)
        return train_config, with_model_switches(model_config, args, init)
    body = ckpt.read_run_config(args.out, train=True)
    train_config = config_from_args(config_from_dict(TrainConfig, body["train"]), args)
    if body["config_class"] == VAEConfig.__name__:
        vae = config_from_dict(VAEConfig, body["config"])
        model_config = dataclasses.replace(preset(args.preset, train_config.layout), vae=vae)
    else:
        model_config = config_from_dict(ModelConfig, body["config"])
    if with_model_switches(model_config, args) != model_config:
        given = [n for n in MODEL_SWITCHES if getattr(args, n, None) is not None]
        raise ValueError(
            f"--resume: {args.out} keeps its model config; drop "
            + ", ".join("--" + n.replace("_", "-") for n in given)
        )
    return train_config, model_config


def _check_dinov2(args: argparse.Namespace, train_config, model_config) -> None:
    """``--dinov2`` fits this run: a co-generation stage started afresh (a resumed run or an
    ``--init`` run already holds its encoder's weights, which would replace the folder's) with
    a ``dinov2`` encoder of the folder's sizes."""
    from mirascene.model.encoders import check_dinov2_folder

    if args.dinov2 is None:
        return
    if train_config.stage == "vae":
        raise ValueError("--dinov2: stage 'vae' has no image encoder")
    for flag, given in (("--resume", args.resume), ("--init", args.init)):
        if given:
            raise ValueError(
                f"--dinov2 with {flag}: that run's model.safetensors already holds the encoder"
            )
    check_dinov2_folder(model_config.encoder, args.dinov2)


def run(args: argparse.Namespace) -> int:
    from mirascene.model.encoders import use_dinov2_weights
    from mirascene.train.loop import DataSpec, train

    train_config, model_config = _configs(args)
    _check_dinov2(args, train_config, model_config)
    data = DataSpec(
        train=args.data,
        val=args.val_data,
        families=tuple(args.families) if args.families else None,
        exclude_families=tuple(args.exclude_families),
        val_families=tuple(args.val_families) if args.val_families else None,
    )
    with use_dinov2_weights(args.dinov2):  # CoGenModel(model_config) in the loop loads them
        result = train(
            train_config,
            model_config,
            data,
            args.out,
            resume=args.resume,
            init=args.init,
            vae_source=args.vae,
            device=resolve_device(args.device),
            progress=not args.quiet,
        )
    val = "" if result.validation is None else f", validation {result.validation.as_dict('')}"
    print(
        f"{train_config.stage}: {result.step} steps in {result.seconds:.1f} s, "
        f"loss {result.loss:.4f}{val}; run in {result.run}"
    )
    return 0
