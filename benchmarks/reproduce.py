"""Reproduce the paper's claims at tiny scale (issue 16): every table beside the paper's.

One shared data set (the data engine, ``tiny`` preset; families ``chair lamp mug vase duck``
held out of all training data), the same budget and seeds for every model, the project's own
commands for every step (``mira-scene data | train | reconstruct | evaluate | correspond``):

- models: CCM (the method), Raw and Coord Cube (``--layout``), CCM w/o joint attention
  (``--no-joint-attention``) and w/o shared PE (``--no-shared-pe``); each pre-trained on object
  views and fine-tuned on scene views (``scripts/train_tiny.sh``'s recipe, fewer steps); one
  frozen VAE for all (trained here, or ``--vae shipped``: the shipped checkpoint's, trained
  with the same held-out families);
- test: ``--scenes`` scene cases made only of the held-out families, reconstructed by every
  model (``reconstruct --checkpoint``; baselines' decoded poses go through the same later
  stages), by the CCM model with each ``--solver``, and by the oracle (ground-truth CCM and
  occupancy: the ceiling, and the ground-truth CCM of table 5; the solver runs start from a
  copy of the CCM run's stage cache, so only ``align`` and after run again); scored by
  ``evaluate`` (its occlusion buckets give table 4) and ``correspond`` (tables 2 and 6).

Resumable: each finished unit (data set, training stage, reconstruction, evaluation) is
recorded in ``WORK/units.json`` with the command it ran and skipped on rerun; an interrupted
training stage continues with ``--resume``. Writes ``benchmarks/results/reproduce.json``,
``docs/results.md`` and ``docs/results/*.png``.

    nice -n 19 python benchmarks/reproduce.py [--budget 1.0] [--quick] [--work DIR]
        [--scenes 24] [--vae train|shipped] [--threads 2] [--page-only]

``--budget 1`` (full: 2,000 object views, 200 training scenes, 300 VAE steps, per model 1,000
pre-training + 150 fine-tuning steps at batch 16, 24 test scenes, 4,096 evaluation samples per
object) was sized to fit 3 hours on the 2-core machine; with ``--vae shipped --scenes 20`` it
took 77 min wall there (2026-12-22, docs/results.md; Coord Cube trains ~4x slower per step
than the others). ``--budget F`` scales every training stage's steps by F. ``--quick`` is a
smoke run: tiny data, 40 + 10 steps per model at batch 4, 3 scenes, 5 sampling steps, the
shipped VAE; its page says so. ``--page-only`` rebuilds the tables, plots and page from the
``--out`` JSON alone (after a change to the page's code).
"""

from __future__ import annotations

import sys

import common

p = common.parser(__doc__, "reproduce")
p.set_defaults(threads=2)
p.add_argument("--budget", type=float, default=1.0, help="scale of the training steps (1: full)")
p.add_argument("--quick", action="store_true", help="smoke run of a few minutes (not a result)")
p.add_argument("--work", help="work folder (default: /tmp/mirascene-reproduce[-quick])")
p.add_argument("--scenes", type=int, help="held-out test scenes (default: 24; quick: 3)")
p.add_argument("--vae", choices=("train", "shipped"), help="(default: train; quick: shipped)")
p.add_argument("--doc", default=None, help="Markdown page (default: docs/results.md)")
p.add_argument(
    "--page-only",
    action="store_true",
    help="rebuild the tables, plots and page from the --out JSON of an earlier run; run nothing",
)
ARGS = p.parse_args()
common.pin_threads(ARGS.threads)

import hashlib
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

import reproduce_tables as tables

ROOT = Path(__file__).resolve().parent.parent
HELD_OUT = ("chair", "lamp", "mug", "vase", "duck")
SHIPPED_VAE = Path("src/mirascene/weights/tiny-ccm/vae")
"""Relative to the checkout (the commands run there), so that the units' keys, which hash the
commands, do not depend on where the checkout is: from another checkout, a run resumes."""
MODELS = {  # name -> switches of `mira-scene train`
    "ccm": ["--layout", "ccm"],
    "raw": ["--layout", "raw"],
    "coord_cube": ["--layout", "coord_cube"],
    "no_joint_attention": ["--layout", "ccm", "--no-joint-attention"],
    "no_shared_pe": ["--layout", "ccm", "--no-shared-pe"],
}
SOLVERS = ("umeyama", "ransac", "irls", "joint")


def plan() -> dict:
    """Sizes of every unit: the full budget scaled by ``--budget``, or the smoke run."""
    if ARGS.quick:
        p = dict(objects=48, scenes=8, val_objects=8, val_scenes=2, test=3, vae_steps=20)
        p |= dict(pre_steps=40, ft_steps=10, batch=4, val_samples=2, val_steps=2)
        p |= dict(sample_steps=5, eval_samples=1024, emd_samples=64, vae="shipped")
    else:
        s = ARGS.budget
        p = dict(objects=2000, scenes=200, val_objects=16, val_scenes=4, test=24)
        p |= dict(vae_steps=max(1, round(300 * s)), pre_steps=max(1, round(1000 * s)))
        p |= dict(ft_steps=max(1, round(150 * s)), batch=16, val_samples=8, val_steps=10)
        p |= dict(sample_steps=None, eval_samples=4096, emd_samples=256, vae="train")
    p["test"] = ARGS.scenes or p["test"]
    p["vae"] = ARGS.vae or p["vae"]
    return p


class Units:
    """``WORK/units.json``: each finished unit's key (a hash of its command and inputs),
    wall seconds and result; :meth:`run` skips a unit whose key is recorded."""

    def __init__(self, work: Path):
        self.path = work / "units.json"
        self.done = json.loads(self.path.read_text()) if self.path.is_file() else {}
        self.ran, self.skipped = [], []

    def key(self, name: str, *parts) -> str:
        return hashlib.sha256(json.dumps([name, *parts], default=str).encode()).hexdigest()[:16]

    def finished(self, name: str, key: str) -> bool:
        return self.done.get(name, {}).get("key") == key

    def run(self, name: str, key: str, fn, clean: Path | None = None):
        if self.finished(name, key):
            self.skipped.append(name)
            return self.done[name].get("result")
        if clean is not None and name in self.done and clean.exists():
            shutil.rmtree(clean)  # finished with other inputs: start that unit again
        log(f"unit {name} ...")
        t0 = time.perf_counter()
        result = fn()
        self.done[name] = {"key": key, "seconds": round(time.perf_counter() - t0, 1)}
        self.done[name]["result"] = result
        self.ran.append(name)
        common.write_json(str(self.path), self.done)
        log(f"unit {name}: done in {self.done[name]['seconds']} s")
        return result


def log(msg: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def cli(*args, quiet: bool = True) -> None:
    """``mira-scene ARGS`` in a child process (this niceness, ``--threads`` threads)."""
    env = os.environ | {"OMP_NUM_THREADS": str(ARGS.threads), "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "mirascene.cli", *(["-q"] if quiet else []), *map(str, args)]
    res = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout).strip().splitlines()[-15:]
        raise RuntimeError(f"{' '.join(cmd[2:])} failed ({res.returncode}):\n" + "\n".join(tail))


def data_units(units: Units, work: Path, P: dict) -> dict:
    """The shared data: training objects and scenes and validation (held-out families
    excluded), the test cases (held-out families only)."""
    specs = {
        "objects": ("objects", P["objects"], 1, ["--exclude-families", *HELD_OUT]),
        "scenes": ("scenes", P["scenes"], 2, ["--exclude-families", *HELD_OUT, "--no-cases"]),
        "val-objects": ("objects", P["val_objects"], 3, ["--exclude-families", *HELD_OUT]),
        "val-scenes": ("scenes", P["val_scenes"], 4, ["--exclude-families", *HELD_OUT]),
        "test": ("scenes", P["test"], 5, ["--families", *HELD_OUT]),
    }
    keys = {}
    for name, (kind, count, seed, extra) in specs.items():
        out = work / "data" / name
        cmd = ["data", kind, "--preset", "tiny", "--quiet", "--seed", seed, "--count", count]
        cmd += [*extra, "--out", out]
        keys[name] = units.key("data/" + name, cmd)

        def make(out=out, cmd=cmd):
            if out.exists():
                shutil.rmtree(out)  # a partial set of an interrupted run
            cli(*cmd)
            return {"count": len(list((out / "samples").iterdir()))}

        units.run("data/" + name, keys[name], make)
    return keys


def train_stage(units: Units, name: str, out: Path, cmd: list, steps: int, deps) -> str:
    """One ``mira-scene train`` stage as a unit; an interrupted or shorter run of the same
    command resumes (``--resume --steps``), another command starts afresh."""
    key = units.key(name, cmd, steps, deps)
    base = units.key(name, cmd, deps)

    def go():
        state = out / "state.pt"
        if state.is_file() and (out / ".base").is_file() and (out / ".base").read_text() == base:
            cli("train", "--out", out, "--steps", steps, "--resume", "--quiet", *cmd, quiet=False)
        else:
            if out.exists():
                shutil.rmtree(out)
            out.mkdir(parents=True)
            (out / ".base").write_text(base)
            cli("train", "--out", out, "--steps", steps, "--quiet", *cmd, quiet=False)
        return tables.training_record(out)

    units.run(name, key, go)
    return key


def train_units(units: Units, work: Path, P: dict, dkeys: dict) -> dict:
    """The VAE (or the shipped one), then every model: pretrain on objects, finetune on
    scenes; returns per model its checkpoint folder and key."""
    d = work / "data"
    if P["vae"] == "shipped":
        vae, vkey = SHIPPED_VAE, units.key("vae", "shipped")
    else:
        vae = work / "runs" / "vae"
        cmd = ["--preset", "tiny", "--stage", "vae", "--data", d / "objects"]
        cmd += ["--val-data", d / "val-objects", "--batch-size", 8, "--lr", 5e-4]
        cmd += ["--final-lr", 1e-4, "--val-samples", P["val_samples"], "--val-every", 0]
        cmd += ["--checkpoint-every", 100, "--log-every", 10]
        vkey = train_stage(units, "train/vae", vae, cmd, P["vae_steps"], dkeys["objects"])
    common_args = ["--preset", "tiny", "--batch-size", P["batch"], "--ema-warmup", "--preload"]
    common_args += ["--val-samples", P["val_samples"], "--val-sampling-steps", P["val_steps"]]
    common_args += ["--val-every", 0, "--checkpoint-every", 100, "--log-every", 5, "--seed", 0]
    models = {}
    for m, switches in MODELS.items():
        pre, ft = work / "runs" / m / "pretrain", work / "runs" / m / "finetune"
        cmd = [*common_args, "--stage", "pretrain", *switches, "--data", d / "objects"]
        cmd += ["--val-data", d / "val-objects", "--vae", vae, "--lr", 6e-4, "--final-lr", 6e-4]
        cmd += ["--warmup-steps", max(1, P["pre_steps"] // 30), "--ema-decay", 0.999]
        deps = [vkey, dkeys["objects"], dkeys["val-objects"]]
        pkey = train_stage(units, f"train/{m}/pretrain", pre, cmd, P["pre_steps"], deps)
        cmd = [*common_args, "--stage", "finetune", *switches, "--data", d / "scenes"]
        cmd += ["--init", pre]
        cmd += ["--val-data", d / "val-scenes", "--lr", 3e-4, "--final-lr", 3e-4]
        cmd += ["--warmup-steps", max(1, P["ft_steps"] // 10), "--ema-decay", 0.99]
        deps = [pkey, dkeys["scenes"], dkeys["val-scenes"]]
        fkey = train_stage(units, f"train/{m}/finetune", ft, cmd, P["ft_steps"], deps)
        models[m] = {"checkpoint": ft, "key": fkey}
    return models


def eval_units(units: Units, work: Path, P: dict, dkeys: dict, models: dict) -> dict:
    """Reconstruct the test cases with every run, then ``evaluate`` and ``correspond`` them."""
    cases = work / "data" / "test" / "cases"
    runs = {"oracle": (["--oracle"], dkeys["test"])}
    steps = [] if P["sample_steps"] is None else ["--steps", P["sample_steps"]]
    for m, info in models.items():
        runs[m] = (["--checkpoint", info["checkpoint"], *steps], info["key"])
    for s in SOLVERS:  # the CCM model's own run (solver ransac) is the RANSAC row
        if s != "ransac":
            runs[f"ccm_{s}"] = runs["ccm"]
    out = {}
    for name, (args, dep) in runs.items():
        solver = name.split("_")[-1] if name.startswith("ccm_") else "ransac"
        rec, ev = work / "rec" / name, work / "eval" / name
        cmd = ["reconstruct", cases, "--out", rec, "--solver", solver, "--seed", 0, *args]
        rkey = units.key("rec/" + rec.name, cmd, dep, dkeys["test"])
        seed = work / "rec" / "ccm" if name.startswith("ccm_") else None

        def reconstruct(cmd=cmd, rec=rec, seed=seed):
            if seed is not None and not rec.exists():  # same predictions: reuse their stages
                for stages in seed.glob("*/stages"):
                    shutil.copytree(stages, rec / stages.parent.name / "stages")
            cli(*cmd)

        units.run("rec/" + rec.name, rkey, reconstruct, clean=rec)
        cmd = ["evaluate", "--pred", rec, "--gt", cases, "--out", ev, "--quiet"]
        cmd += ["--workers", ARGS.threads]  # the protocol runs on one core: a scene per core
        cmd += ["--samples", P["eval_samples"], "--emd-samples", P["emd_samples"]]
        ekey = units.key("eval/" + name, cmd, rkey)

        def evaluate(cmd=cmd, ev=ev):
            cli(*cmd)
            return tables.evaluation_record(ev / "metrics.json")

        out[name] = {"evaluate": units.run("eval/" + name, ekey, evaluate, clean=ev)}
        if name in ("ccm", "no_joint_attention", "no_shared_pe", "oracle"):
            co = work / "correspond" / name
            cmd = ["correspond", "--pred", rec, "--gt", cases, "--out", co]

            def correspond(cmd=cmd, co=co):
                cli(*cmd)
                return json.loads((co / "correspondence.json").read_text())["summary"]

            ckey = units.key("corr/" + name, cmd, rkey)
            out[name]["correspond"] = units.run("corr/" + name, ckey, correspond, clean=co)
        out[name]["rec_key"] = rkey
    ekey = units.key("ccm_error", out["ccm"]["rec_key"], out["oracle"]["rec_key"])
    err = units.run("ccm_error", ekey, lambda: ccm_errors(cases, work / "rec"))
    return {"runs": out, "ccm_error": err}


def ccm_errors(cases: Path, rec: Path) -> dict:
    """Table 5: per valid mask pixel (the object's input mask, where both the model's and the
    oracle's full-image CCM are valid) the error ``|C - C_gt|`` in canonical units (the
    object's canonical cube, side 1); and the paper's definition, ``|s R C + t - P|`` with the
    Sim(3) the solver fitted (``poses.json``, before physics) and the scene point map, in
    scene units (the case depth's)."""
    from mirascene.evaluate.correspondence import read_reconstruction_ccms
    from mirascene.formats.images import read_mask

    canon, scene = [], []
    for case in sorted(c for c in cases.iterdir() if (c / "input" / "scene.png").is_file()):
        model = read_reconstruction_ccms(rec / "ccm" / case.name)
        gt = read_reconstruction_ccms(rec / "oracle" / case.name)
        poses = json.loads((rec / "ccm" / case.name / "poses.json").read_text())
        pcm = np.load(rec / "ccm" / case.name / "pcm.npy").astype(np.float64)
        gt_rows = dict(zip(gt.ids, range(len(gt.ids)), strict=True))
        for row, k in enumerate(model.ids):
            mask = read_mask(case / "input" / f"mask_{k:03d}.png")
            ok = mask & model.valid[row]
            if k in gt_rows:
                both = ok & gt.valid[gt_rows[k]]
                diff = model.ccm[row][both] - gt.ccm[gt_rows[k]][both]
                canon.append(np.linalg.norm(diff, axis=1))
            pose = poses.get(f"object_{k:03d}", {})
            if pose.get("status") == "ok" and "rotation" in pose:
                c = model.ccm[row][ok]
                r, t = np.asarray(pose["rotation"]), np.asarray(pose["translation"])
                placed = pose["scale"] * c @ r.T + t
                scene.append(np.linalg.norm(placed - pcm[ok], axis=1))
    return {
        "canonical": tables.distribution(np.concatenate(canon) if canon else np.zeros(0)),
        "scene": tables.distribution(np.concatenate(scene) if scene else np.zeros(0)),
    }


def main() -> None:
    doc = Path(ARGS.doc) if ARGS.doc else ROOT / "docs" / "results.md"
    if ARGS.page_only:
        result = json.loads(Path(ARGS.out).read_text())
        result["tables"] = tables.build(result)
        common.write_json(ARGS.out, result)
        tables.write_page(result, doc, doc.parent / "results")
        log(f"rebuilt {doc} and the tables of {ARGS.out}")
        return
    P = plan()
    work = Path(ARGS.work or ("/tmp/mirascene-reproduce" + ("-quick" if ARGS.quick else "")))
    work.mkdir(parents=True, exist_ok=True)
    units = Units(work)
    t0 = time.perf_counter()
    dkeys = data_units(units, work, P)
    models = train_units(units, work, P, dkeys)
    evals = eval_units(units, work, P, dkeys, models)
    training = {n: units.done[n]["result"] for n in units.done if n.startswith("train/")}
    result = {
        "smoke_run": ARGS.quick,
        "budget": "quick" if ARGS.quick else ARGS.budget,
        "plan": P,
        "held_out_families": list(HELD_OUT),
        "work": str(work),
        "machine": common.machine(ARGS.threads),
        "unit_seconds": {n: u["seconds"] for n, u in units.done.items()},
        "this_run": {"seconds": round(time.perf_counter() - t0, 1), "ran": units.ran},
        "this_run_skipped": units.skipped,
        "training": training,
        **evals,
        "common_placed": tables.common_placed(work),
    }
    result["tables"] = tables.build(result)
    common.write_json(ARGS.out, result)
    tables.write_page(result, doc, doc.parent / "results")
    log(f"wrote {ARGS.out} and {doc}: ran {len(units.ran)} units, skipped {len(units.skipped)}")


if __name__ == "__main__":
    main()
