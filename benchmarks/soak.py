"""Soak test (not in CI): SIGKILL ``mira-scene reconstruct`` and ``mira-scene data scenes`` at
random moments, rerun, and check the folders byte for byte against clean runs.

Inputs: ``data scenes --count 2 --preset tiny --sources procedural`` makes two cases, A (the
second) and B (the first); clean references are ``reconstruct A`` and ``reconstruct B`` into
fresh folders, and ``data scenes --count DATA_COUNT`` into a fresh folder. Each command runs in
its own process (``python -m mirascene.cli``, its own session); a kill is ``SIGKILL`` to that
process group after a delay drawn uniformly from ``[0, 1.1 t]``, ``t`` the wall time of the
command's clean run (start-up included), so kills land in start-up, in every stage and in the
final swap.

``reconstruct`` (``--kills`` trials): ``OUT`` starts as a copy of the clean run of A (outputs
and stage cache: the old set); ``reconstruct B --out OUT`` is killed; then

- after the kill, ``OUT`` must hold the old set (A) or the new set (B), never a mix; a kill
  between the two renames of the swap leaves no ``OUT`` and the old set in a hidden
  ``.OUT.old-*`` folder beside it (counted as ``swap_window``; the next run puts it back first,
  :mod:`mirascene.formats.transaction`). A folder that is old or new must also pass
  :func:`mirascene.formats.manifest.check_folder` (``evaluate``'s check);
- the rerun of ``reconstruct B --out OUT`` to completion must give the clean run of B, with no
  hidden folder left beside ``OUT``; the cache entries it loaded (from A's cache and from the
  killed run) are counted.

``data scenes`` (``--kills`` trials): the folder starts empty or (every other trial) as a copy
of the clean run (a rerun over a finished dataset); the command is killed; then every visible
file must be byte-identical to the clean run's file of that name (no torn or foreign file), a
visible case folder must be complete, and an index may exist only when the folder is the whole
clean set. Such a folder is ``complete`` or ``partial`` (a subset: data generation writes file
by file and the index last; it does not swap its folder as one set). The rerun to completion
must give the clean folder; hidden leftovers of killed writes are counted.

What "byte for byte" leaves out, exactly:

- ``OUT/stages/`` (the stage cache): not an output (the run's manifest omits it); after a kill
  and a rerun it holds entries of A, of the killed run and of B, each under its key;
- in ``OUT/report.json``: ``stages_s`` and, in every entry of ``stages``, ``seconds``,
  ``cached`` and ``computed`` (timings, and which stages a rerun loaded from the cache): the
  rest of the file is compared after a canonical re-serialisation (sorted keys), every other
  file as raw bytes. ``report.json`` is itself outside the run id (manifest), so nothing else
  is affected;
- hidden files and folders (names starting with a dot) inside a folder: the atomic writes'
  temporary files, counted separately.

Writes ``benchmarks/results/soak.json`` (counts, settings, each trial) and prints the counts.

    nice -n 19 python benchmarks/soak.py [--kills 30] [--data-count 3] [--seed 0] [--keep DIR]
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import common

RUNTIME_REPORT_FIELDS = ("seconds", "cached", "computed")
"""Fields of each ``report.json`` ``stages`` entry that are left out of the comparison."""


def mira(*args: str) -> list[str]:
    return [sys.executable, "-m", "mirascene.cli", *map(str, args)]


def run_clean(cmd: list[str], env: dict, check: bool = True) -> float:
    """Run ``cmd`` to completion; its wall time (``inf`` when it failed and not ``check``)."""
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        if check:
            raise RuntimeError(f"{' '.join(cmd[2:])} failed: {done.stderr.strip()[-500:]}")
        return float("inf")
    return time.perf_counter() - t0


def run_killed(cmd: list[str], env: dict, delay: float) -> bool:
    """Start ``cmd``, SIGKILL its process group after ``delay`` s; whether it was still running
    (False: it finished before the kill)."""
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        proc.wait(timeout=delay)
        return False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return True


def _normalised_report(data: bytes) -> bytes:
    try:
        report = json.loads(data)
    except ValueError:
        return data  # unreadable: compared as bytes (and so differs)
    report.pop("stages_s", None)
    for entry in (report.get("stages") or {}).values():
        if isinstance(entry, dict):
            for field in RUNTIME_REPORT_FIELDS:
                entry.pop(field, None)
    return json.dumps(report, sort_keys=True).encode()


def visible_files(folder: Path, skip_cache: bool) -> dict[str, bytes]:
    """Every visible file under ``folder`` and its bytes (``report.json`` normalised, the stage
    cache left out when ``skip_cache``)."""
    files = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if any(part.startswith(".") for part in rel.parts) or not p.is_file():
            continue
        if skip_cache and rel.parts[0] == "stages":
            continue
        data = p.read_bytes()
        files[rel.as_posix()] = (
            _normalised_report(data) if rel.as_posix() == "report.json" else data
        )
    return files


def hidden_entries(folder: Path) -> int:
    """Hidden files and folders under ``folder``."""
    return sum(1 for p in folder.rglob(".*")) if folder.is_dir() else 0


def beside(out: Path) -> list[Path]:
    return sorted(p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def reconstruct_state(out: Path, old: dict, new: dict) -> str:
    from mirascene.formats.manifest import check_folder

    if out.is_dir():
        files = visible_files(out, skip_cache=True)
        state = "old" if files == old else "new" if files == new else "mix"
        if state != "mix":
            try:
                check_folder(out)
            except ValueError:
                return f"{state}-but-check-fails"
        return state
    olds = [p for p in beside(out) if ".old-" in p.name]
    if len(olds) == 1 and visible_files(olds[0], skip_cache=True) == old:
        return "swap_window"
    return "missing"


def data_state(folder: Path, clean: dict) -> str:
    if not folder.exists():
        return "absent"
    files = visible_files(folder, skip_cache=False)
    if any(clean.get(rel) != data for rel, data in files.items()):
        return "mix"  # a torn file, or one the clean run does not write
    if files == clean:
        return "complete"
    if any(rel.startswith("index/") for rel in files):
        return "mix"  # an index beside missing files
    cases = {rel.split("/")[1] for rel in files if rel.startswith("cases/")}
    for case in cases:
        want = {r for r in clean if r.startswith(f"cases/{case}/")}
        if not want <= files.keys():
            return "mix"  # a visible case folder that is not whole
    return "partial"


def _cache_hits(out: Path) -> int:
    report = json.loads((out / "report.json").read_text())
    return sum(len(e.get("cached", [])) for e in report.get("stages", {}).values())


def soak_reconstruct(work: Path, case_a: Path, case_b: Path, extra, kills, rng, env) -> dict:
    ref_a, ref_b = work / "ref-A", work / "ref-B"
    run_clean(mira("reconstruct", case_a, "--out", ref_a, *extra), env)
    cmd_b = mira("reconstruct", case_b, "--out", work / "T" / "out", *extra)
    t = run_clean(mira("reconstruct", case_b, "--out", ref_b, *extra), env)
    old, new = visible_files(ref_a, True), visible_files(ref_b, True)
    assert old != new
    trials = []
    for i in range(kills):
        shutil.rmtree(work / "T", ignore_errors=True)
        out = work / "T" / "out"
        shutil.copytree(ref_a, out)
        delay = rng.uniform(0.0, 1.1 * t)
        killed = run_killed(cmd_b, env, delay)
        left = [p.name.split("-")[0] for p in beside(out)]
        state = reconstruct_state(out, old, new)
        ok = run_clean(cmd_b, env, check=False) < float("inf")
        same = ok and out.is_dir() and visible_files(out, True) == new
        trial = {"delay_s": round(delay, 3), "killed": killed, "after_kill": state}
        trial |= {"hidden_beside_after_kill": left, "rerun_identical": same}
        trial |= {"hidden_beside_after_rerun": len(beside(out))}
        trial |= {"cache_hits": _cache_hits(out) if ok else None}
        trials.append(trial)
        print(f"reconstruct {i + 1}/{kills}: kill at {delay:.2f} s -> {state}; rerun same: {same}")
    return {"clean_seconds": round(t, 2), "trials": trials}


def soak_data(work: Path, args: list, kills: int, rng, env) -> dict:
    ref = work / "ref-data"
    t = run_clean(mira("data", "scenes", "--out", ref, *args), env)
    clean = visible_files(ref, skip_cache=False)
    trials = []
    for i in range(kills):
        folder = work / "D"
        shutil.rmtree(folder, ignore_errors=True)
        start = "over-complete" if i % 2 else "empty"
        if start == "over-complete":
            shutil.copytree(ref, folder)
        cmd = mira("data", "scenes", "--out", folder, *args)
        delay = rng.uniform(0.0, 1.1 * t)
        killed = run_killed(cmd, env, delay)
        state = data_state(folder, clean)
        hidden_after_kill = hidden_entries(folder)
        ok = run_clean(cmd, env, check=False) < float("inf")
        same = ok and visible_files(folder, skip_cache=False) == clean
        trial = {"start": start, "delay_s": round(delay, 3), "killed": killed}
        trial |= {"after_kill": state, "hidden_after_kill": hidden_after_kill}
        trial |= {"rerun_identical": same, "hidden_after_rerun": hidden_entries(folder)}
        trials.append(trial)
        print(f"data {i + 1}/{kills} ({start}): kill at {delay:.2f} s -> {state}; same: {same}")
    return {"clean_seconds": round(t, 2), "trials": trials}


def _counts(trials: list[dict], good: set[str]) -> dict:
    return {
        "trials": len(trials),
        "killed_while_running": sum(t["killed"] for t in trials),
        "after_kill": dict(Counter(t["after_kill"] for t in trials)),
        "never_a_mix": all(t["after_kill"] in good for t in trials),
        "reruns_identical": sum(t["rerun_identical"] for t in trials),
        "reruns_different": sum(not t["rerun_identical"] for t in trials),
    }


def main() -> int:
    p = common.parser(__doc__, "soak")
    p.add_argument("--kills", type=int, default=30, help="kills per command (default: 30)")
    p.add_argument("--data-count", type=int, default=3, help="scenes of the data soak")
    p.add_argument("--ccm-resolution", type=int, default=64, help="reconstruct's crop size")
    p.add_argument("--model", action="store_true", help="the shipped model, not the oracle")
    p.add_argument("--keep", metavar="DIR", help="work in DIR and keep it (default: a temp dir)")
    args = p.parse_args()
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(args.threads)
    work = Path(args.keep or tempfile.mkdtemp(prefix="mirascene-soak-")).resolve()
    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    t0 = time.perf_counter()
    try:
        gen = ["--count", "2", "--preset", "tiny", "--sources", "procedural", "--quiet"]
        run_clean(mira("data", "scenes", "--out", work / "inputs", *gen, "--seed", 7), env)
        case_b, case_a = sorted((work / "inputs" / "cases").iterdir())[:2]
        extra = ["--ccm-resolution", args.ccm_resolution]
        extra += ["--steps", "4"] if args.model else ["--oracle", "--occupancy-resolution", "32"]
        rec = soak_reconstruct(work, case_a, case_b, extra, args.kills, rng, env)
        data_args = ["--count", args.data_count, "--preset", "tiny", "--seed", "1"]
        data_args += ["--sources", "procedural", "--quiet"]
        data = soak_data(work, data_args, args.kills, rng, env)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    rec_counts = _counts(rec["trials"], {"old", "new", "swap_window"})
    rec_counts["reruns_with_cache_hits"] = sum(bool(t["cache_hits"]) for t in rec["trials"])
    rec_counts["hidden_beside_after_rerun"] = sum(
        t["hidden_beside_after_rerun"] for t in rec["trials"]
    )
    data_counts = _counts(data["trials"], {"absent", "complete", "partial"})
    data_counts["hidden_after_rerun"] = sum(t["hidden_after_rerun"] for t in data["trials"])
    result = {
        "settings": {
            "kills": args.kills,
            "seed": args.seed,
            "predictor": "model (shipped, 4 steps)" if args.model else "oracle",
            "ccm_resolution": args.ccm_resolution,
            "data_count": args.data_count,
            "kill_delay": "uniform in [0, 1.1 x clean wall time]",
            "excluded": {
                "reconstruct": "OUT/stages/; report.json stages_s and stages.*."
                + "{seconds,cached,computed}; hidden files",
                "data": "hidden files (counted)",
            },
        },
        "machine": common.machine(args.threads),
        "seconds": round(time.perf_counter() - t0, 1),
        "reconstruct": {"counts": rec_counts, **rec},
        "data_scenes": {"counts": data_counts, **data},
    }
    common.write_json(args.out, result)
    print(json.dumps({"reconstruct": rec_counts, "data_scenes": data_counts}, indent=2))
    ok = rec_counts["never_a_mix"] and data_counts["never_a_mix"]
    ok = ok and not rec_counts["reruns_different"] and not data_counts["reruns_different"]
    print(f"wrote {args.out}: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
