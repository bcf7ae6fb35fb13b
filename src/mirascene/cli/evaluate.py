"""``mira-scene evaluate``: the paper's metrics of predicted scenes against case folders.

mira-scene evaluate --pred DIR --gt DIR --out DIR [--shard i/n] [--workers N] [--protocol P] [...]

``--gt`` holds case folders (``CASE/gt/scene_camera.glb``, ``CASE/gt/camera.json``); ``--pred``
one folder per case with the same name holding ``scene.glb`` (``--pred-file``), as
``mira-scene reconstruct`` writes it, with its ``poses.json``. Every ground-truth object is
scored: an object the prediction lacks (failed, not in ``scene.glb``, or marked failed in
``poses.json``) gets the worst-case values (docs/metrics.md) and the tables say how many were
placed. Objects are paired by id, or (``--matching``; by default where
``PRED/masks/masks.json`` says a segmenter made the masks, ``reconstruct --masks auto|sam``) by
a Hungarian matching of the predicted masks to ``CASE/input/mask_NNN.png`` on 2D IoU (at least
``--match-iou``, 0.5): an unmatched GT object is scored as failed (status ``unmatched``), an
unmatched prediction is counted as a false positive (:mod:`mirascene.evaluate.matching`). Only
an unreadable or missing prediction is an error row, and so is a prediction folder
whose files disagree with the run id its ``poses.json`` records (a file left by another run, a
changed or missing file: :func:`mirascene.formats.manifest.check_folder`). Each scene's result is
written to ``OUT/scenes/<case>.json`` as soon as it is done, with the prediction it scored (the
scene file's absolute path and its folder's run id); the tables are then rebuilt from every
record under ``OUT/scenes`` that matches the settings, that prediction and the run id the
folder records now (others are stale, from another ``--pred`` or an earlier reconstruction,
and skipped with a warning), so that after all shards of a run (``--shard i/n``, item ``j`` for
``j mod n = i``) have finished, running any of them again with ``--collect`` writes the
complete tables (``--workers N`` evaluates N scenes at once in one command, with the same
results):

    OUT/objects.csv   one row per GT object     OUT/metrics.json  settings, summary, all rows
    OUT/scenes.csv    one row per scene         OUT/metrics.md    the paper's table

``--protocol ours`` (the default) is this project's protocol; ``--protocol release`` follows the
official release's evaluator where the two differ (:mod:`mirascene.evaluate.release`;
docs/metrics.md, "The two protocols"). Every field of
:class:`~mirascene.evaluate.settings.EvaluationConfig` is an option on top of that preset
(``--renormalize 0``: 3D-IoU's single pass of the paper's text; ``--no-silhouettes``: no 2D-IoU
renders; ``--matching id|masks``; ``--icp-*``: the robust ICP's settings). The settings, with
the protocol's name, go into every record and ``metrics.json``.

Exit status: 1 when every scene evaluated (with ``--collect``: every record collected) is an
error row, with the first error on stderr; 0 otherwise.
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

from mirascene.cli.arguments import add_config_arguments, config_from_args, shard_arg
from mirascene.config import Shard
from mirascene.evaluate.settings import PROTOCOLS, EvaluationConfig
from mirascene.vis.tables import csv_number, strict_json

COLUMNS = ("cd", "fscore", "emd", "iou_3d", "icp_rot", "iou_2d", "add_s")
"""The paper's column order (equal to ``mirascene.evaluate.protocol.METRICS``)."""
LABELS = {
    "cd": "CD ↓",
    "fscore": "FS@{tau} ↑",
    "emd": "EMD ↓",
    "iou_3d": "3D-IoU ↑",
    "icp_rot": "ICP-Rot ↓",
    "iou_2d": "2D-IoU ↑",
    "add_s": "ADD-S ↓",
}


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="paper metrics (CD, FS, EMD, 3D-IoU, ICP-Rot, 2D-IoU, ADD-S) of predicted scenes",
        description="Evaluate predicted scene.glb files against case folders with the paper's "
        "protocol: per-object normalisation and robust ICP for the geometry metrics, one "
        "scene-level robust ICP for 3D-IoU, no alignment for ADD-S, ICP-Rot and 2D-IoU.",
    )
    p.add_argument("--pred", required=True, metavar="DIR", help="one folder per case")
    p.add_argument("--gt", required=True, metavar="DIR", help="folder of case folders")
    p.add_argument("--out", required=True, metavar="DIR", help="where tables are written")
    p.add_argument(
        "--pred-file",
        default="scene.glb",
        metavar="PATH",
        help="scene file inside a pred case (default: scene.glb)",
    )
    p.add_argument(
        "--shard", type=shard_arg, default=Shard(), metavar="i/n", help="evaluate cases j = i mod n"
    )
    p.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="ours",
        help="the preset the settings below start from: ours (default), this project's "
        "protocol; release, the official release's evaluator where the two differ (its sampler "
        "and 4096-sample diameter, EMD after isotropic normalisation and plain ICP, estimated "
        "fine-ICP normals, 3D-IoU of the posed samples without alignment, 2D-IoU rays through "
        "pixel corners, no clipping; docs/metrics.md)",
    )
    add_config_arguments(
        p,
        EvaluationConfig,
        "evaluation settings (each overrides --protocol's preset; the defaults shown are ours)",
    )
    p.add_argument(
        "--collect", action="store_true", help="only rebuild the tables from OUT/scenes/*.json"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="scenes evaluated at once, in N processes (default 1; the protocol runs on one "
        "core, so N up to the core count divides the wall time)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from mirascene.evaluate.protocol import summarize
    from mirascene.formats.cases import find_cases

    config = evaluation_config(args)
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    cases = find_cases(args.gt)
    if not cases:
        raise ValueError(f"{args.gt}: no case folders (CASE/input/scene.png)")
    out = Path(args.out)
    settings = strict_json(asdict(config) | {"protocol": config.protocol})
    judged = []  # the scenes this run decides its exit status on
    if not args.collect:
        jobs = [
            (cases[j], _prediction(args, cases[j].name), j, config, settings, out)
            for j in args.shard.items(len(cases))
        ]
        bar = tqdm(total=len(jobs), desc=f"evaluate {args.shard}", unit="scene", disable=args.quiet)
        for result in _evaluate_all(jobs, args.workers):
            judged.append(result)
            bar.update()
            bar.set_postfix(errors=sum(r.error is not None for r in judged))
        bar.close()
        judged.sort(key=lambda r: r.index)
    results = _collect(out, [_prediction(args, c.name) | {"name": c.name} for c in cases], settings)
    summary = summarize(results)
    _write_tables(out, results, summary, settings, config.fscore_threshold)
    print(
        f"wrote {out / 'metrics.md'}: {summary.scenes} scenes evaluated "
        f"({summary.placed}/{summary.objects} objects placed"
        + (f", {summary.false_positives} false positives" if summary.false_positives else "")
        + f"), {summary.errors} errors, "
        f"{len(cases) - len(results)} of {len(cases)} cases not yet evaluated"
    )
    judged = results if args.collect else judged
    if judged and all(r.error is not None for r in judged):
        first = judged[0]
        print(
            f"mira-scene evaluate: error: every scene is an error ({len(judged)}), "
            f"first {first.name}: {first.error}",
            file=sys.stderr,
        )
        return 1
    return 0


def _evaluate_one(case, pred: dict, index: int, config, settings: dict, out: Path):
    """Evaluate one case and write its record ``OUT/scenes/<case>.json``; the result."""
    from mirascene.evaluate.protocol import evaluate_case
    from mirascene.formats.atomic import write_text_atomic

    result = evaluate_case(case, pred["pred"], index=index, config=config)
    record = {"settings": settings, **pred, "result": strict_json(result.to_dict())}
    write_text_atomic(out / "scenes" / f"{case.name}.json", json.dumps(record))
    return result


def _evaluate_all(jobs: list, workers: int):
    """The results of :func:`_evaluate_one` for every job, as each finishes: in this process,
    or in ``workers`` spawned processes (each scene's result is the same either way: its
    samples are seeded by its index)."""
    workers = min(workers, len(jobs))
    if workers <= 1:
        yield from (_evaluate_one(*job) for job in jobs)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")  # no forked copies of a threaded parent
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        yield from (f.result() for f in as_completed(pool.submit(_evaluate_one, *j) for j in jobs))


def evaluation_config(args: argparse.Namespace) -> EvaluationConfig:
    """The :class:`~mirascene.evaluate.settings.EvaluationConfig` of the command line: the
    preset of ``--protocol`` with the settings the user gave on top."""
    return config_from_args(EvaluationConfig.preset(args.protocol), args)


def _prediction(args: argparse.Namespace, name: str) -> dict:
    """What a record of case ``name`` is keyed by: the absolute path of its scene file and the
    run id its folder's ``poses.json`` records now (None: none, or unreadable)."""
    from mirascene.formats.manifest import POSES, recorded_run_id

    pred = (Path(args.pred) / name / args.pred_file).resolve()
    try:
        rid = recorded_run_id(pred.parent / POSES)
    except ValueError:  # the evaluation reports it as the scene's error
        rid = None
    return {"pred": str(pred), "run_id": rid}


def _collect(out: Path, expected: list[dict], settings: dict):
    """The records under ``out/scenes`` of the cases ``expected`` (``name``, ``pred``,
    ``run_id``) written with the same settings for the same prediction and run."""
    from mirascene.evaluate.protocol import SceneResult

    results = []
    for want in expected:
        path = out / "scenes" / f"{want['name']}.json"
        if not path.is_file():
            continue
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            print(f"warning: {path}: unreadable record ({err}); skipped", file=sys.stderr)
            continue
        if not isinstance(record, dict) or record.get("settings") != settings:
            print(f"warning: {path}: written with other settings; skipped", file=sys.stderr)
            continue
        if record.get("pred") != want["pred"]:
            print(f"warning: {path}: a record of {record.get('pred')}; skipped", file=sys.stderr)
            continue
        if record.get("run_id") != want["run_id"]:
            got = record.get("run_id")
            print(
                f"warning: {path}: a record of run {got}, not {want['run_id']}; skipped",
                file=sys.stderr,
            )
            continue
        results.append(SceneResult.from_dict(record["result"]))
    return results


def _write_tables(out: Path, results, summary, settings: dict, tau: float) -> None:
    from mirascene.evaluate.occlusion import summarize_by_occlusion
    from mirascene.formats.atomic import write_text_atomic

    objects = io.StringIO()
    w = csv.writer(objects, lineterminator="\n")
    w.writerow(["scene", "index", "name", "placed", *COLUMNS, "alignment", "status", "occlusion"])
    for r in results:
        for o in r.objects:
            values = [csv_number(getattr(o, c)) for c in COLUMNS]
            row = [r.name, o.index, o.name, int(o.placed), *values, o.alignment, o.status]
            w.writerow([*row, csv_number(o.occlusion)])
    scenes = io.StringIO()
    w = csv.writer(scenes, lineterminator="\n")
    w.writerow(["scene", "objects", "placed", *COLUMNS, "frame", "seconds", "error"])
    for r in results:
        means = r.means()
        row = [r.name, len(r.objects), r.placed, *(csv_number(means[c]) for c in COLUMNS)]
        w.writerow([*row, r.frame, f"{r.seconds:.2f}", r.error or ""])
    write_text_atomic(out / "objects.csv", objects.getvalue())
    write_text_atomic(out / "scenes.csv", scenes.getvalue())
    doc = {
        "settings": settings,
        "columns": list(COLUMNS),
        "higher_is_better": ["fscore", "iou_3d", "iou_2d"],
        "summary": asdict(summary),
        "occlusion": [asdict(b) for b in summarize_by_occlusion(results, COLUMNS)],
        "scenes": [r.to_dict() for r in results],
    }
    write_text_atomic(out / "metrics.json", json.dumps(strict_json(doc), indent=1))
    md = markdown_table(results, summary, tau) + occlusion_table(results, tau)
    write_text_atomic(out / "metrics.md", md)


def occlusion_table(results, tau: float = 0.1) -> str:
    """The metrics by the paper's occlusion buckets of the GT objects (``< 0.2``, ``0.2-0.6``,
    ``> 0.6``; object-equal means, :mod:`mirascene.evaluate.occlusion`), as a Markdown section;
    empty when no case has ``gt/occlusion.json``."""
    from mirascene.evaluate.occlusion import summarize_by_occlusion

    buckets = summarize_by_occlusion(results, COLUMNS)
    if not buckets:
        return ""
    labels = [LABELS[c].format(tau=f"{tau:g}") for c in COLUMNS]
    lines = [
        "",
        "By occlusion of the ground-truth objects (1 - visible / amodal pixels; every object "
        "weighs the same):",
        "",
        "| Occlusion | Placed | " + " | ".join(labels) + " |",
        "| --- | ---: | " + " | ".join("---:" for _ in COLUMNS) + " |",
    ]
    for b in buckets:
        cells = " | ".join(format_metric(c, b.means[c]) for c in COLUMNS)
        lines.append(f"| {b.bucket} | {b.placed}/{b.objects} | {cells} |")
    return "\n".join(lines) + "\n"


def markdown_table(results, summary, tau: float = 0.1) -> str:
    """The paper's table: one row per evaluated scene with its *Placed* column (objects placed /
    ground-truth objects; the others are scored at the worst-case values), the scene-equal
    ``summary`` mean, then the scenes not evaluated with their errors."""
    labels = [LABELS[c].format(tau=f"{tau:g}") for c in COLUMNS]
    lines = [
        "| Scene | Placed | " + " | ".join(labels) + " |",
        "| --- | ---: | " + " | ".join("---:" for _ in COLUMNS) + " |",
    ]
    for r in results:
        if r.error is None:
            means = r.means()
            cells = " | ".join(format_metric(c, means[c]) for c in COLUMNS)
            lines.append(f"| {r.name} | {r.placed}/{len(r.objects)} | {cells} |")
    cells = " | ".join(f"**{format_metric(c, summary.means[c])}**" for c in COLUMNS)
    placed = f"{summary.placed}/{summary.objects}"
    lines.append(f"| **Mean ({summary.scenes} scenes)** | {placed} | {cells} |")
    if summary.false_positives:
        lines += [
            "",
            f"False positives (predicted objects matched to no ground-truth object, "
            f"not scored): {summary.false_positives}.",
        ]
    errors = [r for r in results if r.error is not None]
    if errors:
        lines += ["", f"Not evaluated ({len(errors)}):", ""]
        lines += [f"- `{r.name}`: {r.error}" for r in errors]
    return "\n".join(lines) + "\n"


def format_metric(metric: str, value: float) -> str:
    """A table cell: ICP-Rot in degrees to 2 decimals, the others to 4; a dash for NaN."""
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value:.2f}" if metric == "icp_rot" else f"{value:.4f}"
