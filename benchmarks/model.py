"""The co-generation model: sizes, tokens, counted FLOPs of ``paper`` and CPU speed of ``tiny``.

- parameter counts of ``paper`` (built on the meta device: no memory, no init) and ``tiny``, per
  part (MoT transformer, image encoder, condition embeddings) and of the sparse-structure VAE,
  for each layout stream (``ccm``, ``raw``, ``coord_cube``);
- tokens per stream: geometry and layout tokens of the joint self-attention, and the condition
  tokens each expert cross-attends to;
- FLOPs of ``paper`` counted by ``torch.utils.flop_counter.FlopCounterMode`` on meta tensors
  (matmuls, convolutions and attention; 1 multiply-add = 2 FLOPs): one transformer pass at
  batch 1, a sampling step with CFG (the conditional and unconditional passes, batch 2), the
  image encoder once per sample (4 images), the VAE decode once per sample, and a 30-step
  sample in total;
- ``tiny`` on CPU: median seconds of the transformer forward (no grad) and of
  ``flow_loss`` forward + backward, at ``--batch`` samples, after an untimed warm-up.

Writes ``benchmarks/results/model.json`` and prints Markdown tables.

    python benchmarks/model.py [--batch 4] [--repeats 10] [--threads 1]
"""

from __future__ import annotations

import argparse

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "model")
    p.add_argument("--batch", type=int, default=4, help="tiny timing batch (paper: 4 per GPU)")
    p.add_argument("--repeats", type=int, default=10, help="timed repeats (median reported)")
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)

import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from mirascene.model import CoGenModel, Conditions, SparseStructureVAE, flow_loss, paper, tiny
from mirascene.vis.tables import markdown_table

LAYOUTS = ("ccm", "raw", "coord_cube")


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def fake_batch(cfg, b: int, device) -> dict:
    """Random tensors with the keys and shapes of a collated ``SampleDataset`` batch."""
    size = 518 if cfg.encoder.image_size == 518 else 128
    return common.synthetic_batch(cfg, b, ARGS.seed, device, size)


def meta_batch(cfg, b: int) -> dict:
    with torch.device("meta"):
        r, n, cube = cfg.layout.ccm_resolution, cfg.vae.resolution, cfg.layout.coord_cube_resolution
        return {
            "image": torch.empty(b, 3, 518, 518),
            "mask": torch.empty(b, 1, 518, 518),
            "crop_image": torch.empty(b, 3, r, r),
            "crop_mask": torch.empty(b, 1, r, r),
            "crop_pcm": torch.empty(b, 3, r, r),
            "occupancy": torch.empty(b, 1, n, n, n),
            "coord_cube": torch.empty(b, cube**3, 3),
        }


def flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def sizes(name: str, layout: str, model: CoGenModel, vae: SparseStructureVAE, cond) -> dict:
    ng, nl = model.transformer.num_tokens
    return {
        "preset": name,
        "layout": layout,
        "parameters": count(model),
        "transformer": count(model.transformer),
        "encoder": count(model.encoder),
        "condition_embeddings": count(model) - count(model.transformer) - count(model.encoder),
        "vae": count(vae),
        "geometry_tokens": ng,
        "layout_tokens": nl,
        "geometry_condition_tokens": cond.geometry.shape[1],
        "layout_condition_tokens": cond.layout.shape[1],
    }


def paper_row(layout: str) -> tuple[dict, dict]:
    cfg = paper(layout)
    with torch.device("meta"):
        model, vae = CoGenModel(cfg), SparseStructureVAE(cfg.vae)
        b = meta_batch(cfg, 1)
        cond = model.encode_conditions(b)
        xg, xl, t = (
            torch.empty(model.geometry_shape(1)),
            torch.empty(model.layout_shape(1)),
            torch.rand(1),
        )
        pixels = None if cond.pixels is None else torch.cat([cond.pixels, cond.pixels])
        cond2 = Conditions(torch.cat([cond.geometry] * 2), torch.cat([cond.layout] * 2), pixels)
        xg2, xl2, t2 = torch.cat([xg, xg]), torch.cat([xl, xl]), torch.cat([t, t])
        row = sizes("paper", layout, model, vae, cond)
        one = flops(lambda: model(xg, xl, t, cond))
        step = flops(lambda: model(xg2, xl2, t2, cond2))
        enc = flops(lambda: model.encode_conditions(b))
        dec = flops(lambda: vae.decode(xg))
    steps, scale = cfg.flow.steps, cfg.flow.guidance_scale
    f = {
        "layout": layout,
        "transformer_pass_tflops": one / 1e12,
        "sampling_step_cfg_tflops": step / 1e12,
        "encoder_tflops": enc / 1e12,
        "vae_decode_tflops": dec / 1e12,
        "sample_tflops": (steps * step + enc + dec) / 1e12,
        "steps": steps,
        "guidance_scale": scale,
    }
    return row, f


def timed(fn) -> float:
    fn()
    times = []
    for _ in range(ARGS.repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def tiny_row(layout: str) -> tuple[dict, dict]:
    cfg = tiny(layout)
    torch.manual_seed(ARGS.seed)
    model, vae = CoGenModel(cfg), SparseStructureVAE(cfg.vae)
    b = fake_batch(cfg, ARGS.batch, "cpu")
    with torch.no_grad():
        cond = model.encode_conditions(b)
        latent = vae.encode(b["occupancy"]).mean
    xg, xl = (
        torch.randn(model.geometry_shape(ARGS.batch)),
        torch.randn(model.layout_shape(ARGS.batch)),
    )
    t = torch.rand(ARGS.batch)

    def forward():
        with torch.no_grad():
            model(xg, xl, t, cond)

    def train_step():
        model.zero_grad(set_to_none=True)
        flow_loss(model, b, latent, cfg.flow, torch.Generator().manual_seed(0)).total.backward()

    speed = {
        "layout": layout,
        "batch": ARGS.batch,
        "forward_s": timed(forward),
        "forward_backward_s": timed(train_step),
    }
    return sizes("tiny", layout, model, vae, cond), speed


def main() -> None:
    torch.set_num_threads(ARGS.threads)
    size_rows, flop_rows, speed_rows = [], [], []
    for layout in LAYOUTS:
        row, f = paper_row(layout)
        size_rows.append(row)
        flop_rows.append(f)
    for layout in LAYOUTS:
        row, s = tiny_row(layout)
        size_rows.append(row)
        speed_rows.append(s)
    result = {
        "machine": common.machine(ARGS.threads, torch=torch.__version__),
        "sizes": size_rows,
        "paper_flops": flop_rows,
        "tiny_cpu": speed_rows,
    }
    common.write_json(ARGS.out, result)
    print(
        markdown_table(
            size_rows,
            [
                ("preset", "preset", "{}"),
                ("layout", "layout", "{}"),
                ("parameters", "params", "{:,}"),
                ("transformer", "MoT", "{:,}"),
                ("encoder", "encoder", "{:,}"),
                ("vae", "VAE", "{:,}"),
                ("geometry_tokens", "geo tok", "{}"),
                ("layout_tokens", "layout tok", "{}"),
                ("geometry_condition_tokens", "geo cond", "{}"),
                ("layout_condition_tokens", "layout cond", "{}"),
            ],
        )
    )
    print()
    print(
        markdown_table(
            flop_rows,
            [
                ("layout", "paper layout", "{}"),
                ("transformer_pass_tflops", "pass (B=1) TFLOP", "{:.2f}"),
                ("sampling_step_cfg_tflops", "step w/ CFG TFLOP", "{:.2f}"),
                ("encoder_tflops", "encoder TFLOP", "{:.2f}"),
                ("vae_decode_tflops", "VAE decode TFLOP", "{:.3f}"),
                ("sample_tflops", "30-step sample TFLOP", "{:.1f}"),
            ],
        )
    )
    print()
    print(
        markdown_table(
            speed_rows,
            [
                ("layout", "tiny layout", "{}"),
                ("batch", "batch", "{}"),
                ("forward_s", "forward s", "{:.4f}"),
                ("forward_backward_s", "fwd+bwd s", "{:.4f}"),
            ],
        )
    )


if __name__ == "__main__":
    main()
