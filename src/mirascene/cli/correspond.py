"""``mira-scene correspond``: the 3D-2D correspondence protocol of the paper's comparison with
CUPID (Table 3) on reconstruction folders.

    mira-scene correspond --gt CASES --pred PREDICTIONS --out DIR [--thresholds 0.01 0.05]

``--gt`` holds case folders, ``--pred`` one ``mira-scene reconstruct`` folder per case with the
same name: its ``scene.glb`` and ``poses.json`` (the placed objects and their Sim(3)),
``ccm/NNN.npy`` (the full-image CCMs) and ``pcm.npy`` (the scene point map; a CCM pixel counts
where it is finite and non-zero and the point map has depth). Per GT object, three pairs of
visible-surface point sets are compared (:mod:`mirascene.evaluate.correspondence`), all in the GT
object's box (centre 0, longest side 1):

- **Mesh+GT**: the depth of the posed predicted meshes rendered through the case's camera
  against the GT render's, and the 2D IoU of the two visible masks;
- **CCM+GT**: the CCM-induced points ``s R C(u) + t`` against the GT render's depth;
- **CCM+Mesh**: the CCM-induced points against the predicted meshes' own depth.

Each reports the L1 Chamfer distance (CD) and the F-score at each threshold (FS@0.01, FS@0.05).
Writes ``OUT/correspondence.csv`` (one row per GT object), ``OUT/correspondence.json``
(settings, summary, rows) and ``OUT/correspondence.md`` (the summary table; object-equal means,
docs/metrics.md). Exit status 1 when every case is an error, 0 otherwise.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from mirascene.cli.arguments import positive_float, shard_arg
from mirascene.config import Shard
from mirascene.vis.tables import csv_number, strict_json

LABELS = {"mesh_gt": "Mesh+GT", "ccm_gt": "CCM+GT", "ccm_mesh": "CCM+Mesh"}


def register(sub) -> None:
    p = sub.add_parser(
        "correspond",
        help="3D-2D correspondence of reconstructions (Mesh+GT, CCM+GT, CCM+Mesh; CD, FS, 2D-IoU)",
        description="Score reconstruction folders with the 3D-2D correspondence protocol of "
        "the paper's CUPID comparison: CD, F-scores and 2D-IoU of visible-surface points.",
    )
    p.add_argument("--pred", required=True, metavar="DIR", help="one reconstruction per case")
    p.add_argument("--gt", required=True, metavar="DIR", help="folder of case folders")
    p.add_argument("--out", required=True, metavar="DIR", help="where the tables are written")
    p.add_argument(
        "--thresholds",
        nargs="+",
        type=positive_float,
        default=[0.01, 0.05],
        metavar="TAU",
        help="F-score thresholds in GT-box units (default: 0.01 0.05)",
    )
    p.add_argument("--shard", type=shard_arg, default=Shard(), metavar="i/n")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mirascene.evaluate.correspondence import correspond_case, summarize_correspondence
    from mirascene.formats.cases import find_cases

    cases = find_cases(args.gt)
    if not cases:
        raise ValueError(f"{args.gt}: no case folders (CASE/input/scene.png)")
    thresholds = tuple(args.thresholds)
    results = [
        correspond_case(cases[j], Path(args.pred) / cases[j].name, thresholds)
        for j in args.shard.items(len(cases))
    ]
    summary = summarize_correspondence(results, thresholds)
    write_tables(Path(args.out), results, summary, thresholds)
    errors = [r for r in results if r.error is not None]
    print(
        f"wrote {Path(args.out) / 'correspondence.md'}: {len(results) - len(errors)} cases, "
        f"{summary[0].objects} objects, {len(errors)} errors"
    )
    if results and len(errors) == len(results):
        print(f"mira-scene correspond: error: {errors[0].name}: {errors[0].error}", file=sys.stderr)
        return 1
    return 0


def write_tables(out: Path, results, summary, thresholds) -> None:
    """``correspondence.csv``, ``.json`` and ``.md`` of ``results`` into ``out``."""
    from mirascene.formats.atomic import write_text_atomic

    fs = [f"fs@{t:g}" for t in thresholds]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = [f"{s}_{m}" for s in LABELS for m in ("cd", *fs)]
    w.writerow(["scene", "index", "placed", "iou_2d", *head, "ccm_points"])
    for r in results:
        for o in r.objects:
            cells = []
            for s in LABELS:
                score = getattr(o, s)
                vals = (
                    [math.nan] * (1 + len(fs))
                    if score is None
                    else [score.chamfer, *score.f_scores]
                )
                cells += [csv_number(v) for v in vals]
            points = "" if o.ccm_gt is None else o.ccm_gt.points
            w.writerow([r.name, o.index, int(o.placed), csv_number(o.iou_2d), *cells, points])
    write_text_atomic(out / "correspondence.csv", buf.getvalue())
    doc = {
        "settings": {"thresholds": list(thresholds)},
        "summary": [asdict(s) for s in summary],
        "scenes": [
            {"name": r.name, "error": r.error, "objects": [asdict(o) for o in r.objects]}
            for r in results
        ],
    }
    write_text_atomic(out / "correspondence.json", json.dumps(strict_json(doc), indent=1))
    write_text_atomic(out / "correspondence.md", markdown_table(results, summary, thresholds))


def markdown_table(results, summary, thresholds) -> str:
    """The paper's Table 3 layout: one row per setting, CD ↓, FS@tau ↑ ..., 2D-IoU ↑ (Mesh+GT)."""
    labels = ["CD ↓", *(f"FS@{t:g} ↑" for t in thresholds), "2D-IoU ↑"]
    lines = [
        "| Setting | Objects | " + " | ".join(labels) + " |",
        "| --- | ---: | " + " | ".join("---:" for _ in labels) + " |",
    ]
    for s in summary:
        cells = [_cell(s.cd), *(_cell(f) for f in s.f_scores), _cell(s.iou_2d)]
        lines.append(f"| {LABELS[s.setting]} | {s.objects} | " + " | ".join(cells) + " |")
    errors = [r for r in results if r.error is not None]
    if errors:
        lines += ["", f"Not evaluated ({len(errors)}):", ""]
        lines += [f"- `{r.name}`: {r.error}" for r in errors]
    return "\n".join(lines) + "\n"


def _cell(v: float) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.4f}"
