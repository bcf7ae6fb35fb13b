"""The tables, claims, plots and page of ``benchmarks/reproduce.py`` (issue 16).

Every paper number below is copied from /work/shared/paper/mira-scene.tex (tables
``layout``, ``architecture_ablation``, ``3d-2d-correspondence``, ``correspondence_error_
distribution``, ``occlusion_analysis`` and the solver paragraph of the appendix); every "ours"
number is read from the run's own files. A claim is a direction (A beats B), marked
``reproduced`` when our numbers go the same way, ``not reproduced`` when not, ``not testable``
when a number is missing; each not-reproduced claim lists the measurements beside it.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

METRICS = ("cd", "fscore", "emd", "iou_3d", "icp_rot", "iou_2d", "add_s")
LOWER = {"cd", "emd", "icp_rot", "add_s"}
LABEL = {"cd": "CD", "fscore": "FS@0.1", "emd": "EMD", "iou_3d": "3D-IoU", "icp_rot": "ICP-Rot"}
LABEL |= {"iou_2d": "2D-IoU", "add_s": "ADD-S"}
NAMES = {"ccm": "CCM", "raw": "Raw", "coord_cube": "Coord Cube", "oracle": "oracle (GT CCM)"}
NAMES |= {"no_joint_attention": "w/o joint attention", "no_shared_pe": "w/o shared PE"}
PAPER_LAYOUT = {
    "raw": {"cd": 0.053, "fscore": 0.626, "iou_3d": 0.365, "icp_rot": 10.12, "iou_2d": 0.358},
    "coord_cube": {
        "cd": 0.049,
        "fscore": 0.632,
        "iou_3d": 0.379,
        "icp_rot": 10.03,
        "iou_2d": 0.381,
    },
    "ccm": {"cd": 0.021, "fscore": 0.843, "iou_3d": 0.727, "icp_rot": 5.616, "iou_2d": 0.783},
}
PAPER_ARCH = {  # CCM+Mesh: 2D-IoU, CD, FS@0.01, FS@0.05
    "no_joint_attention": (0.535, 0.070, 0.125, 0.505),
    "no_shared_pe": (0.747, 0.019, 0.349, 0.925),
    "ccm": (0.757, 0.017, 0.383, 0.940),
}
PAPER_CORR = {  # 2D-IoU, CD, FS@0.01, FS@0.05
    "mesh_gt": (0.795, 0.023, 0.456, 0.885),
    "ccm_gt": (None, 0.021, 0.523, 0.898),
    "ccm_mesh": (None, 0.012, 0.546, 0.977),
}
PAPER_OCC = {"< 0.2": (41.8, 0.752), "0.2-0.6": (35.5, 0.724), "> 0.6": (22.7, 0.635)}
PAPER_ERR = {"median": 0.046, "mean": 0.097, "p75": 0.103, "p90": 0.205, "p95": 0.395}
PAPER_ERR |= {"p99": 0.882}
PAPER_SOLVER = {"ransac_over_umeyama": 13.4, "irls_over_ransac": 1.0}
SETTINGS = {"mesh_gt": "Mesh+GT", "ccm_gt": "CCM+GT", "ccm_mesh": "CCM+Mesh"}


def training_record(run: Path) -> dict:
    """The end of a training run: its last logged loss and its final validation."""
    loss, val = {}, {}
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "loss" in row:
            loss = {k: v for k, v in row.items() if k in ("step", "loss", "geometry", "layout")}
        if any(k.startswith("val/") for k in row):
            val = {k[4:]: v for k, v in row.items() if k.startswith("val/")}
    return {"last": loss, "validation": val}


def evaluation_record(path: Path) -> dict:
    doc = json.loads(path.read_text())
    return {"summary": doc["summary"], "occlusion": doc["occlusion"]}


def distribution(e: np.ndarray) -> dict:
    if len(e) == 0:
        return {"pixels": 0}
    q = np.percentile(e, [50, 75, 90, 95, 99])
    keys = ("median", "p75", "p90", "p95", "p99")
    return {"pixels": len(e), "mean": float(e.mean()), **dict(zip(keys, map(float, q)))}


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def _better(a, b, metric: str) -> bool | None:
    a, b = _num(a), _num(b)
    if not (math.isfinite(a) and math.isfinite(b)):
        return None
    return a < b if metric in LOWER or metric.endswith("cd") else a > b


def _claim(text: str, paper: str, ours: str, ok: bool | None, involved=()) -> dict:
    verdict = {True: "reproduced", False: "not reproduced", None: "not testable"}[ok]
    return {"claim": text, "paper": paper, "ours": ours, "verdict": verdict, "involved": involved}


def _corr(run: dict, setting: str) -> dict:
    for s in run.get("correspond") or []:
        if s["setting"] == setting:
            return {"cd": s["cd"], "fs01": s["f_scores"][0], "fs05": s["f_scores"][1]} | {
                "iou_2d": s.get("iou_2d"),
                "objects": s["objects"],
            }
    return {}


def build(r: dict) -> dict:
    """Every table (paper beside ours) and every claim with its verdict."""
    runs = r["runs"]
    mean = {n: run["evaluate"]["summary"]["means"] for n, run in runs.items()}
    t = {}
    rows = []
    for m in ("raw", "coord_cube", "ccm", "oracle"):
        s = runs[m]["evaluate"]["summary"]
        rows.append({"model": m, "paper": PAPER_LAYOUT.get(m, {}), "ours": mean[m]})
        rows[-1]["placed"] = f"{s['placed']}/{s['objects']}"
    f = "{:.3f}"
    claims = [
        _claim(
            f"CCM beats Raw and Coord Cube on {LABEL[k]}",
            f"{PAPER_LAYOUT['ccm'][k]} vs {PAPER_LAYOUT['raw'][k]} / "
            f"{PAPER_LAYOUT['coord_cube'][k]}",
            f"{f.format(_num(mean['ccm'][k]))} vs {f.format(_num(mean['raw'][k]))} / "
            f"{f.format(_num(mean['coord_cube'][k]))}",
            None
            if None in (_better(mean["ccm"][k], mean[b][k], k) for b in ("raw", "coord_cube"))
            else all(_better(mean["ccm"][k], mean[b][k], k) for b in ("raw", "coord_cube")),
            ("ccm", "raw", "coord_cube"),
        )
        for k in ("iou_3d", "iou_2d", "cd", "fscore", "icp_rot")
    ]
    t["layout"] = {"rows": rows, "claims": claims}

    rows, claims = [], []
    for m in ("no_joint_attention", "no_shared_pe", "ccm"):
        ours = _corr(runs[m], "ccm_mesh") | {
            "iou_2d_mesh_gt": _corr(runs[m], "mesh_gt").get("iou_2d")
        }
        rows.append({"model": m, "paper": PAPER_ARCH[m], "ours": ours})
    full = rows[2]["ours"]
    for m, i in (("no_joint_attention", 0), ("no_shared_pe", 1)):
        o = rows[i]["ours"]
        for key, j, metric in (("fs05", 3, "fs05"), ("cd", 1, "cd")):
            claims.append(
                _claim(
                    f"full beats {NAMES[m]} on CCM+Mesh {'FS@0.05' if key == 'fs05' else 'CD'}",
                    f"{PAPER_ARCH['ccm'][j]} vs {PAPER_ARCH[m][j]}",
                    f"{_fmt(full.get(key))} vs {_fmt(o.get(key))}",
                    _better(full.get(key), o.get(key), metric),
                    ("ccm", m),
                )
            )
    t["architecture"] = {"rows": rows, "claims": claims}

    solver = {}
    for s in ("umeyama", "ransac", "irls", "joint"):
        run = runs["ccm" if s == "ransac" else f"ccm_{s}"]["evaluate"]["summary"]
        solver[s] = run["means"] | {"placed": f"{run['placed']}/{run['objects']}"}
    iou = {s: _num(v["iou_3d"]) for s, v in solver.items()}
    placed = runs["ccm"]["evaluate"]["summary"]["placed"]

    def gain(a: str, b: str) -> float:
        return 100 * (iou[a] / iou[b] - 1) if iou[b] > 0 else float("nan")

    def testable(ok: bool | None) -> bool | None:
        return None if placed == 0 else ok  # a tie of nothing placed is no evidence

    finite = all(map(math.isfinite, (iou["irls"], iou["ransac"])))
    claims = [
        _claim(
            "RANSAC + Umeyama beats plain Umeyama on 3D-IoU",
            f"+{PAPER_SOLVER['ransac_over_umeyama']}%",
            f"{_pct(gain('ransac', 'umeyama'))} ({iou['ransac']:.3f} vs {iou['umeyama']:.3f})",
            testable(_better(iou["ransac"], iou["umeyama"], "iou_3d")),
            ("ccm",),
        ),
        _claim(
            "IRLS-Huber is at least as good as RANSAC on 3D-IoU",
            f"+{PAPER_SOLVER['irls_over_ransac']}%",
            f"{_pct(gain('irls', 'ransac'))} ({iou['irls']:.3f} vs {iou['ransac']:.3f})",
            testable(iou["irls"] >= iou["ransac"] if finite else None),
            ("ccm",),
        ),
    ]
    for c in claims if placed == 0 else ():
        c["why_untestable"] = "the CCM model placed no object"
    t["solver"] = {"rows": solver, "claims": claims}

    buckets = {b["bucket"]: b for b in runs["ccm"]["evaluate"]["occlusion"]}
    total = sum(b["objects"] for b in buckets.values()) or 1
    rows = [
        {"bucket": k, "paper": PAPER_OCC[k], "objects": buckets.get(k, {}).get("objects", 0)}
        | {"share": 100 * buckets.get(k, {}).get("objects", 0) / total}
        | {"iou_3d": buckets.get(k, {}).get("means", {}).get("iou_3d")}
        for k in PAPER_OCC
    ]
    seen = [x for x in rows if x["objects"] and x["iou_3d"] is not None]
    mono = (
        None
        if len(seen) < 2
        else all(a["iou_3d"] >= b["iou_3d"] for a, b in itertools.pairwise(seen))
    )
    claims = [
        _claim(
            "3D-IoU falls as occlusion grows (bucket by bucket)",
            "0.752 > 0.724 > 0.635",
            " > ".join(f"{x['iou_3d']:.3f} ({x['bucket']})" for x in seen) or "no bucket",
            mono,
            ("ccm",),
        )
    ]
    if len(seen) < 2:
        claims[0]["why_untestable"] = f"objects in only {len(seen)} bucket(s)"
    t["occlusion"] = {"rows": rows, "claims": claims}

    err = r["ccm_error"]
    claims = []
    for name, what in (("scene", "|s R C + t - P|, the paper's"), ("canonical", "|C - C_gt|")):
        c = err[name]
        tail = None
        if c.get("pixels"):
            tail = c["mean"] > c["median"] and c["p99"] > 4 * c["median"]
        ours = "–"
        if c.get("pixels"):
            ours = f"mean {c['mean']:.3f}, median {c['median']:.3f}, p99 {c['p99']:.3f} = "
            ours += f"{c['p99'] / max(c['median'], 1e-12):.1f} x median"
        claims.append(
            _claim(
                f"the CCM error ({what}) is long-tailed (mean > median, p99 > 4 x median)",
                "mean 0.097 > median 0.046, p99 0.882 = 19 x median",
                ours,
                tail,
                ("ccm",),
            )
        )
        if not c.get("pixels"):
            claims[-1]["why_untestable"] = "no valid pixel: no object placed or no CCM"
    t["ccm_error"] = {"paper": PAPER_ERR, "ours": err, "claims": claims}

    rows = [{"setting": s, "paper": PAPER_CORR[s], "ours": _corr(runs["ccm"], s)} for s in SETTINGS]
    o = {x["setting"]: x["ours"] for x in rows}
    claims = [
        _claim(
            "CCM+GT beats Mesh+GT on FS@0.05 (the CCM is closer to GT than the mesh)",
            "0.898 vs 0.885",
            f"{_fmt(o['ccm_gt'].get('fs05'))} vs {_fmt(o['mesh_gt'].get('fs05'))}",
            _better(o["ccm_gt"].get("fs05"), o["mesh_gt"].get("fs05"), "fs05"),
            ("ccm",),
        ),
        _claim(
            "CCM+Mesh beats CCM+GT on FS@0.05 (geometry and CCM agree with each other)",
            "0.977 vs 0.898",
            f"{_fmt(o['ccm_mesh'].get('fs05'))} vs {_fmt(o['ccm_gt'].get('fs05'))}",
            _better(o["ccm_mesh"].get("fs05"), o["ccm_gt"].get("fs05"), "fs05"),
            ("ccm",),
        ),
    ]
    t["correspondence"] = {"rows": rows, "claims": claims}
    for table in t.values():
        for cl in table["claims"]:
            if cl["verdict"] == "not reproduced":
                cl["measured"] = evidence(r, cl["involved"])
    specific_reasons(r, t)
    return t


GROUPS = {"layout": ("ccm", "raw", "coord_cube"), "irls": ("ccm", "ccm_irls")}
"""Runs compared on the ground-truth objects that all of them placed."""


def common_placed(work: Path) -> dict:
    """Per group of :data:`GROUPS`, each run's object-equal means over the GT objects that every
    run of the group placed (a failed object scores at the caps: this separates how often a
    model places an object from how well), from ``WORK/eval/<run>/metrics.json``."""
    rows = {}
    for name in {n for names in GROUPS.values() for n in names}:
        doc = json.loads((work / "eval" / name / "metrics.json").read_text())
        rows[name] = {
            (sc["name"], o["index"]): o
            for sc in doc["scenes"]
            if not sc.get("error")
            for o in sc["objects"]
        }
    out = {}
    for group, names in GROUPS.items():
        keys = [k for k in rows[names[0]] if all(rows[n].get(k, {}).get("placed") for n in names)]
        means = {
            n: {
                m: float(np.nanmean([_num(rows[n][k][m]) for k in keys])) if keys else None
                for m in METRICS
            }
            for n in names
        }
        out[group] = {"objects": len(keys), "total": len(rows[names[0]]), "means": means}
    return out


def specific_reasons(r: dict, t: dict) -> None:
    """Put the measurement that bears on each claim that did not reproduce first in its
    ``measured`` list: the means over the objects every compared run placed, bucket sizes, the
    model's CCM and occupancy against their trivial peers."""
    common = r.get("common_placed", {})
    val = r["training"].get("train/ccm/finetune", {}).get("validation", {})
    runs = r["runs"]

    def placed(n):
        s = runs[n]["evaluate"]["summary"]
        return f"{s['placed']}/{s['objects']}"

    def first(claim, line):
        claim["measured"] = [line, *claim.get("measured", [])]

    lay = common.get("layout")
    for cl in t["layout"]["claims"]:
        if cl["verdict"] != "not reproduced" or not lay:
            continue
        k = next(k for k in METRICS if cl["claim"].endswith(f"on {LABEL[k]}"))
        m = lay["means"]
        head = f"no GT object of {lay['total']} was placed by all three"
        if lay["objects"]:
            head = (
                f"{LABEL[k]} on the {lay['objects']} of {lay['total']} GT objects that all "
                f"three placed: CCM {_fmt(m['ccm'][k])} vs Raw {_fmt(m['raw'][k])} / Coord "
                f"Cube {_fmt(m['coord_cube'][k])}"
            )
        first(
            cl,
            f"{head}; CCM places {placed('ccm')} (a failed fit scores at the cap), Raw "
            f"{placed('raw')} and Coord Cube {placed('coord_cube')} (a decoded pose always "
            "places)",
        )
    irls = common.get("irls")
    for cl in t["solver"]["claims"]:
        if cl["verdict"] == "not reproduced" and irls and cl["claim"].startswith("IRLS"):
            m = irls["means"]
            first(
                cl,
                (
                    f"3D-IoU on the {irls['objects']} of {irls['total']} GT objects that both "
                    f"placed: IRLS {_fmt(m['ccm_irls']['iou_3d'])} vs RANSAC "
                    f"{_fmt(m['ccm']['iou_3d'])}; IRLS places {placed('ccm_irls')}, RANSAC "
                    f"{placed('ccm')}"
                ),
            )
    for cl in t["occlusion"]["claims"]:
        if cl["verdict"] == "not reproduced":
            sizes = " / ".join(f"{x['objects']} ({x['bucket']})" for x in t["occlusion"]["rows"])
            first(cl, f"objects per bucket: {sizes}; the test scenes hold few occluded objects")
    for cl in t["ccm_error"]["claims"] + t["correspondence"]["claims"]:
        if cl["verdict"] == "not reproduced" and "ccm_l1" in val:
            l1, zero = _num(val["ccm_l1"]), _num(val.get("zero_ccm_l1"))
            occ, mean = _num(val.get("occupancy_iou")), _num(val.get("mean_shape_iou"))
            ccm = "no better than C = 0"
            if l1 < zero:
                ccm = f"only {100 * (1 - l1 / zero):.0f}% below C = 0's"
            shape = "below the mean shape's" if occ < mean else "above the mean shape's"
            first(
                cl,
                f"the model's validation CCM L1 {_fmt(l1)} vs {_fmt(zero)} for predicting "
                f"C = 0 ({ccm}), occupancy IoU {_fmt(occ)} vs {_fmt(mean)} for the mean shape "
                f"({shape})",
            )


def evidence(r: dict, involved) -> list[str]:
    """What was measured about the models of a claim that did not reproduce: each one's last
    training loss and its final validation against the CCM-free peer, and the oracle."""
    out = []
    for m in involved:
        ft = r["training"].get(f"train/{m}/finetune", {})
        pre = r["training"].get(f"train/{m}/pretrain", {})
        v = ft.get("validation", {})
        p_last, f_last = pre.get("last", {}), ft.get("last", {})
        line = (
            f"{NAMES.get(m, m)}: loss at the end {_fmt(p_last.get('loss'))} "
            f"(pretrain, step {p_last.get('step')}) and "
            f"{_fmt(f_last.get('loss'))} (finetune, step {f_last.get('step')})"
        )
        if "pose_iou" in v:
            peer = v.get("ccm_free_pose_iou")
            line += (
                f"; validation pose box 3D-IoU {_fmt(v['pose_iou'])} vs the CCM-free peer "
                f"{_fmt(peer)}, failed fits {_fmt(v.get('failed_fits'))}; occupancy IoU "
                f"{_fmt(v.get('occupancy_iou'))} vs the mean shape {_fmt(v.get('mean_shape_iou'))}"
            )
            if _num(v["pose_iou"]) <= _num(peer):
                line += " -> under-trained: its poses do not beat the CCM-free peer"
        out.append(line)
    o = r["runs"]["oracle"]["evaluate"]["summary"]["means"]
    out.append(
        f"oracle (GT CCM and occupancy, same later stages): 3D-IoU {_fmt(o['iou_3d'])}, "
        f"2D-IoU {_fmt(o['iou_2d'])}, CD {_fmt(o['cd'])} (what the later stages allow)"
    )
    return out


def _pct(v: float) -> str:
    return f"{v:+.1f}%" if math.isfinite(v) else "–"


def _fmt(v, spec: str = "{:.3f}") -> str:
    v = _num(v)
    return "–" if not math.isfinite(v) else spec.format(v)


def write_page(r: dict, doc: Path, pngs: Path) -> None:
    from reproduce_page import page

    pngs.mkdir(parents=True, exist_ok=True)
    doc.write_text(page(r, pngs, doc.parent))
