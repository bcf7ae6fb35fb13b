"""``docs/results.md`` and its bar plots (PIL: matplotlib is not in the venv) for
``benchmarks/reproduce.py``; the numbers come from :func:`reproduce_tables.build`."""

from __future__ import annotations

import math
import os
from pathlib import Path

from PIL import Image, ImageDraw

from reproduce_tables import LABEL, METRICS, NAMES, SETTINGS, _fmt, _num

COLOURS = [(120, 120, 120), (31, 119, 180), (255, 127, 14), (44, 160, 44)]


def bars(path: Path, title: str, groups: list[str], series: dict[str, list]) -> None:
    """A grouped bar chart: one group per label, one bar per series (NaN: no bar)."""
    w, h, left, bottom, top = 720, 360, 60, 60, 40
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    vals = [_num(v) for vs in series.values() for v in vs]
    vmax = max([v for v in vals if math.isfinite(v)] + [1e-9]) * 1.15
    d.text((left, 10), title, fill="black")
    d.line([(left, top), (left, h - bottom), (w - 10, h - bottom)], fill="black")
    for i in range(5):
        y = h - bottom - (h - bottom - top) * i / 4
        d.text((5, y - 6), f"{vmax * i / 4:.3g}", fill="black")
    gw = (w - left - 20) / len(groups)
    bw = gw * 0.8 / len(series)
    for g, label in enumerate(groups):
        x0 = left + 10 + g * gw
        d.text((x0, h - bottom + 8), label[:22], fill="black")
        for s, vs in enumerate(series.values()):
            v = _num(vs[g])
            if not math.isfinite(v):
                continue
            x = x0 + s * bw
            y = h - bottom - (h - bottom - top) * v / vmax
            d.rectangle([x, y, x + bw - 2, h - bottom], fill=COLOURS[s % len(COLOURS)])
            d.text((x, y - 12), f"{v:.2f}", fill="black")
    for s, name in enumerate(series):
        x = w - 170
        d.rectangle([x, 30 + 16 * s, x + 10, 40 + 16 * s], fill=COLOURS[s % len(COLOURS)])
        d.text((x + 14, 29 + 16 * s), name, fill="black")
    img.save(path)


def _claims(table: dict) -> list[str]:
    out = ["", "| Claim | Paper | Ours | Verdict |", "| --- | --- | --- | --- |"]
    for c in table["claims"]:
        why = f" ({c['why_untestable']})" if "why_untestable" in c else ""
        cells = [_cell(c[k]) for k in ("claim", "paper", "ours")]
        out.append("| " + " | ".join(cells) + f" | **{c['verdict']}**{_cell(why)} |")
    failed = [c for c in table["claims"] if c.get("measured")]
    if failed:
        names = "; ".join(c["claim"] for c in failed)
        out += ["", f"**Not reproduced** ({names}). Measured beside it:", ""]
        lines = dict.fromkeys(m for c in failed for m in c["measured"])  # once each, in order
        out += [f"- {m}" for m in sorted(lines, key=lambda m: m.startswith("oracle"))]
    return out


def _cell(text: str) -> str:
    """A Markdown table cell: its pipes escaped."""
    return str(text).replace("|", "\\|")


def _img(name: str, pngs: Path, base: Path, alt: str) -> str:
    return f"![{alt}]({os.path.relpath(pngs / name, base)})"


def page(r: dict, pngs: Path, base: Path) -> str:
    t, P = r["tables"], r["plan"]
    n_test = P["test"]
    if r["smoke_run"]:
        head = [
            "# Reproduction of the paper's claims: SMOKE RUN, NOT A RESULT",
            "",
            f"> **This page comes from `benchmarks/reproduce.py --quick`**: {P['objects']} object "
            f"views, {P['scenes']} scenes, {P['pre_steps']} + {P['ft_steps']} training steps per "
            f"model at batch {P['batch']}, {n_test} test scenes. It proves that the script runs "
            "end to end; its numbers say nothing about the paper's claims. Rerun without "
            "`--quick` for the result.",
        ]
    else:
        head = [f"# Reproduction of the paper's claims at tiny scale (budget {r['budget']})"]
    held = ", ".join(r["held_out_families"])
    vae = "the shipped checkpoint's VAE" if P["vae"] == "shipped" else f"{P['vae_steps']} VAE steps"
    out = head + [
        "",
        "Produced by `benchmarks/reproduce.py` (numbers also in "
        "`benchmarks/results/reproduce.json`). One shared data set from the data engine (tiny "
        f"preset): {P['objects']} object views, {P['scenes']} scene views for fine-tuning, "
        f"families **{held}** held out of all training. Every model gets {vae}, "
        f"{P['pre_steps']} pre-training steps (object views) and {P['ft_steps']} fine-tuning "
        f"steps (scene views) at batch {P['batch']}, seed 0. Test: {n_test} scene cases made "
        "only of the held-out families, reconstructed with `mira-scene reconstruct "
        "--checkpoint` (the baselines' decoded poses go through the same later stages, physics "
        "included) and scored with `mira-scene evaluate` (our protocol, "
        f"{P['eval_samples']} samples per object) and `mira-scene correspond`. Failed objects "
        "count at the worst-case values. The *oracle* row (ground-truth CCM and occupancy "
        "through the same stages) is the ceiling of the later stages, not a model.",
        "",
        "## 1. Layout representation",
        "",
        "| Layout | Placed | " + " | ".join(f"{LABEL[m]} (paper / ours)" for m in METRICS) + " |",
        "| --- | ---: | " + " | ".join("---:" for _ in METRICS) + " |",
    ]
    for row in t["layout"]["rows"]:
        cells = [f"{row['paper'].get(m, '–')} / {_fmt(row['ours'][m])}" for m in METRICS]
        out.append(f"| {NAMES[row['model']]} | {row['placed']} | " + " | ".join(cells) + " |")
    lay = t["layout"]["rows"]
    bars(
        pngs / "layout.png",
        "Layout: 3D-IoU and 2D-IoU (paper vs ours)",
        [f"{NAMES[x['model']]} {k}" for x in lay[:3] for k in ("3D", "2D")],
        {
            "paper": [x["paper"].get(k) for x in lay[:3] for k in ("iou_3d", "iou_2d")],
            "ours": [x["ours"][k] for x in lay[:3] for k in ("iou_3d", "iou_2d")],
        },
    )
    out += [
        "",
        "Lower is better for CD, EMD, ICP-Rot (degrees), ADD-S; the paper gives no EMD "
        "or ADD-S for this table.",
        "",
        _img("layout.png", pngs, base, "layout"),
    ]
    out += _claims(t["layout"])

    out += [
        "",
        "## 2. Architecture (CCM+Mesh consistency)",
        "",
        "| Model | 2D-IoU (paper; ours: Mesh+GT) | CD | FS@0.01 | FS@0.05 | Objects |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in t["architecture"]["rows"]:
        p, o = row["paper"], row["ours"]
        cells = [f"{p[0]} / {_fmt(o.get('iou_2d_mesh_gt'))}", f"{p[1]} / {_fmt(o.get('cd'))}"]
        cells += [f"{p[2]} / {_fmt(o.get('fs01'))}", f"{p[3]} / {_fmt(o.get('fs05'))}"]
        out.append(
            f"| {NAMES[row['model']]} | " + " | ".join(cells) + f" | {o.get('objects', 0)} |"
        )
    arch = t["architecture"]["rows"]
    bars(
        pngs / "architecture.png",
        "Architecture: CCM+Mesh FS@0.05 (paper vs ours)",
        [NAMES[x["model"]] for x in arch],
        {"paper": [x["paper"][3] for x in arch], "ours": [x["ours"].get("fs05") for x in arch]},
    )
    out += [
        "",
        "Cells are paper / ours. `mira-scene correspond` has no CCM+Mesh 2D-IoU; the "
        "2D-IoU column's ours is the Mesh+GT mask IoU.",
        "",
        _img("architecture.png", pngs, base, "architecture"),
    ]
    out += _claims(t["architecture"])

    out += [
        "",
        "## 3. Alignment solver (CCM model, full pipeline)",
        "",
        "| Solver | Placed | 3D-IoU | 2D-IoU | CD | ICP-Rot |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for s, m in t["solver"]["rows"].items():
        out.append(
            f"| {s} | {m['placed']} | {_fmt(m['iou_3d'])} | {_fmt(m['iou_2d'])} | "
            f"{_fmt(m['cd'])} | {_fmt(m['icp_rot'], '{:.2f}')} |"
        )
    sol = t["solver"]["rows"]
    bars(
        pngs / "solver.png",
        "Solver: 3D-IoU (ours)",
        list(sol),
        {"ours": [v["iou_3d"] for v in sol.values()]},
    )
    out += [
        "",
        "Paper: RANSAC +13.4% 3D-IoU over plain Umeyama; IRLS-Huber +1.0% over RANSAC; "
        "no number for the joint (shared-up) solver.",
        "",
        _img("solver.png", pngs, base, "solver"),
    ]
    out += _claims(t["solver"])

    out += [
        "",
        "## 4. Occlusion (CCM model)",
        "",
        "| Occlusion rate | Objects (paper %) | Objects (ours) | 3D-IoU paper | 3D-IoU ours |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for x in t["occlusion"]["rows"]:
        out.append(
            f"| {x['bucket']} | {x['paper'][0]}% | {x['objects']} ({x['share']:.1f}%) | "
            f"{x['paper'][1]} | {_fmt(x['iou_3d'])} |"
        )
    occ = t["occlusion"]["rows"]
    bars(
        pngs / "occlusion.png",
        "Occlusion buckets: 3D-IoU (paper vs ours)",
        [x["bucket"] for x in occ],
        {"paper": [x["paper"][1] for x in occ], "ours": [x["iou_3d"] for x in occ]},
    )
    out += [
        "",
        "Occlusion = 1 - visible / amodal pixels of each GT object; object-equal means.",
        "",
        _img("occlusion.png", pngs, base, "occlusion"),
    ]
    out += _claims(t["occlusion"])

    e = t["ccm_error"]
    keys = ("median", "mean", "p75", "p90", "p95", "p99")
    out += [
        "",
        "## 5. Correspondence error distribution (CCM model)",
        "",
        "| Error | Pixels | " + " | ".join(keys) + " |",
        "| --- | ---: | " + " | ".join("---:" for _ in keys) + " |",
        "| paper: \\|s R C + t - P\\| (BlendSwap units) | – | "
        + " | ".join(str(e["paper"][k]) for k in keys)
        + " |",
    ]
    for name, label in (
        ("canonical", "ours: \\|C - C_gt\\| (canonical units: object cube side 1)"),
        ("scene", "ours: \\|s R C + t - P\\| (scene units of the case depth)"),
    ):
        d = e["ours"][name]
        out.append(
            f"| {label} | {d.get('pixels', 0)} | " + " | ".join(_fmt(d.get(k)) for k in keys) + " |"
        )
    c = e["ours"]["canonical"]
    bars(
        pngs / "ccm_error.png",
        "CCM error percentiles (paper vs ours |C - C_gt|)",
        list(keys),
        {"paper": [e["paper"][k] for k in keys], "ours": [c.get(k) for k in keys]},
    )
    out += [
        "",
        "Pooled over the valid pixels of every object's input mask (the model's CCM and "
        "the oracle's ground-truth CCM both valid; the scene-unit row: objects the model "
        "placed, with the Sim(3) the solver fitted, before the physics stage).",
        "",
        _img("ccm_error.png", pngs, base, "ccm error"),
    ]
    out += _claims(t["ccm_error"])

    out += [
        "",
        "## 6. 3D-2D correspondence protocol (CCM model)",
        "",
        "| Setting | Objects | 2D-IoU | CD | FS@0.01 | FS@0.05 |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for x in t["correspondence"]["rows"]:
        p, o = x["paper"], x["ours"]
        out.append(
            f"| {SETTINGS[x['setting']]} | {o.get('objects', 0)} | "
            f"{_fmt(p[0])} / {_fmt(o.get('iou_2d'))} | {p[1]} / {_fmt(o.get('cd'))} | "
            f"{p[2]} / {_fmt(o.get('fs01'))} | {p[3]} / {_fmt(o.get('fs05'))} |"
        )
    cr = t["correspondence"]["rows"]
    bars(
        pngs / "correspondence.png",
        "Correspondence: FS@0.05 (paper vs ours)",
        [SETTINGS[x["setting"]] for x in cr],
        {"paper": [x["paper"][3] for x in cr], "ours": [x["ours"].get("fs05") for x in cr]},
    )
    out += [
        "",
        "Cells are paper / ours; F-score thresholds in GT-box units.",
        "",
        _img("correspondence.png", pngs, base, "correspondence"),
    ]
    out += _claims(t["correspondence"])

    out += [
        "",
        "## Training (the end of each run)",
        "",
        "| Model | pretrain loss | finetune loss | val pose box 3D-IoU | CCM-free peer "
        "| failed fits |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for m in NAMES:
        if m == "oracle":
            continue
        pre = r["training"].get(f"train/{m}/pretrain", {})
        ft = r["training"].get(f"train/{m}/finetune", {})
        v = ft.get("validation", {})
        out.append(
            f"| {NAMES[m]} | {_fmt(pre.get('last', {}).get('loss'))} | "
            f"{_fmt(ft.get('last', {}).get('loss'))} | {_fmt(v.get('pose_iou'))} | "
            f"{_fmt(v.get('ccm_free_pose_iou'))} | {_fmt(v.get('failed_fits'))} |"
        )
    secs = r["unit_seconds"]
    out += [
        "",
        "Validation: the last one of each fine-tuning run, on "
        f"{P['val_samples']} samples of the validation scenes (seen families); Raw and "
        "Coord Cube validate their decoded pose. Wall seconds per unit (this machine, "
        f"shared): {sum(secs.values()):.0f} s in all; "
        + ", ".join(f"{k} {v:.0f}" for k, v in secs.items())
        + ".",
    ]
    return "\n".join(out) + "\n"
