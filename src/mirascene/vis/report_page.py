"""``OUT/report.html``: one self-contained page per reconstruction.

The page opens from disk with no server and no network: every picture is a PNG embedded as a
``data:`` URI, the style sheet is inline and there is no script. It shows the input image, the
masks, the overlay and the novel view, per object its crop and its CCM (the same square window
the model saw, :func:`mirascene.geometry.crop.crop_box_from_mask`), the per-object table
(status, correspondences, inliers, residuals) and, when the run was scored, the metrics.

:func:`report_html` is a pure function of a :class:`ReportPage`; :func:`read_report_page`
builds one from an output folder's files (``input.png``, ``masks/NNN.png``, ``overlay.png``,
``novel.png``, ``ccm/NNN.png``, the ``poses.json`` entries and ``report.json``'s objects);
:func:`write_report_page` writes it.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from mirascene.formats.atomic import write_text_atomic
from mirascene.formats.images import read_image, read_mask
from mirascene.geometry.crop import crop_box_from_mask, crop_image
from mirascene.vis.colors import masks_to_rgb

__all__ = [
    "PAGE",
    "ObjectRow",
    "ReportPage",
    "object_rows",
    "read_report_page",
    "report_html",
    "write_report_page",
]

PAGE = "report.html"
"""The page's name in an output folder."""
CROP_SIZE = 128
"""Side in pixels of the per-object crops shown."""


@dataclass(frozen=True)
class ObjectRow:
    """One row of the per-object table (None: not known, e.g. the object failed first)."""

    name: str
    """Node name, ``object_NNN``."""
    status: str
    message: str = ""
    correspondences: int | None = None
    inliers: int | None = None
    inlier_ratio: float | None = None
    residual_median: float | None = None
    """Median residual ``||P - (s R C + t)||`` over all pairs (scene units)."""
    residual_p90: float | None = None
    inlier_rmse: float | None = None
    scale: float | None = None


@dataclass(frozen=True, eq=False)
class ReportPage:
    """Everything the page shows. Pictures are ``(h, w, 3)`` uint8 RGB arrays."""

    title: str
    image: np.ndarray
    """The input image."""
    masks: np.ndarray | None
    """``(K, H, W)`` bool masks (None: not recorded)."""
    rows: tuple[ObjectRow, ...]
    overlay: np.ndarray | None = None
    novel: np.ndarray | None = None
    crops: tuple[np.ndarray | None, ...] = ()
    """Per object, the image crop (None: an empty mask)."""
    ccm_crops: tuple[np.ndarray | None, ...] = ()
    """Per object, the CCM colours in the same window (None: no CCM)."""
    metrics: Mapping[str, float | int | str] | None = None
    """Scene metrics when the run was scored (name -> value), else None."""
    notes: tuple[str, ...] = field(default_factory=tuple)
    """Lines shown under the title (depth source, run id, ...)."""


def object_rows(poses: Mapping[str, Mapping], objects: Sequence[Mapping] = ()) -> list[ObjectRow]:
    """Table rows from ``poses.json`` entries (``object_NNN`` keys; other keys, such as a
    ``floor`` entry, are skipped) and ``report.json``'s ``objects`` (their correspondences)."""
    counts = {f"object_{o['index']:03d}": o.get("correspondences") for o in objects}
    rows = []
    for name, e in sorted(poses.items()):
        if not name.startswith("object_") or not isinstance(e, Mapping):
            continue
        res = e.get("residuals") or {}
        rows.append(
            ObjectRow(
                name=name,
                status=str(e.get("status", "?")),
                message=str(e.get("message") or ""),
                correspondences=counts.get(name),
                inliers=e.get("inliers"),
                inlier_ratio=e.get("inlier_ratio"),
                residual_median=res.get("median"),
                residual_p90=res.get("p90"),
                inlier_rmse=res.get("inlier_rmse"),
                scale=e.get("scale"),
            )
        )
    return rows


def report_html(page: ReportPage) -> str:
    """The page as one HTML string (no external reference: pictures are ``data:`` URIs)."""
    esc = html.escape
    parts = [
        "<!doctype html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{esc(page.title)}</title>",
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>{esc(page.title)}</h1>",
    ]
    parts += [f'<p class="note">{esc(n)}</p>' for n in page.notes]
    ok = sum(r.status == "ok" for r in page.rows)
    parts.append(f"<p>{ok} of {len(page.rows)} objects placed.</p>")
    pictures = [("input", page.image)]
    if page.masks is not None and len(page.masks):
        pictures.append(("masks", masks_to_rgb(page.image, page.masks)))
    pictures += [
        (n, a) for n, a in (("overlay", page.overlay), ("novel view", page.novel)) if a is not None
    ]
    parts.append('<div class="row">' + "".join(_figure(n, a, 224) for n, a in pictures) + "</div>")
    if page.metrics:
        parts.append("<h2>Metrics</h2><table><tr><th>metric</th><th>value</th></tr>")
        parts += [f"<tr><td>{esc(k)}</td><td>{_fmt(v)}</td></tr>" for k, v in page.metrics.items()]
        parts.append("</table>")
    parts.append("<h2>Objects</h2>")
    parts.append("<table><tr>" + "".join(f"<th>{esc(c)}</th>" for c in _COLUMNS) + "</tr>")
    for k, r in enumerate(page.rows):
        crop = page.crops[k] if k < len(page.crops) else None
        ccm = page.ccm_crops[k] if k < len(page.ccm_crops) else None
        cells = [
            esc(r.name),
            f'<span class="{"ok" if r.status == "ok" else "bad"}">{esc(r.status)}</span>'
            + (f"<br><small>{esc(r.message)}</small>" if r.message else ""),
            _fmt(r.correspondences),
            _fmt(r.inliers),
            _fmt(r.inlier_ratio),
            _fmt(r.residual_median),
            _fmt(r.residual_p90),
            _fmt(r.inlier_rmse),
            _fmt(r.scale),
            _img(crop, 96) if crop is not None else "",
            _img(ccm, 96) if ccm is not None else "",
        ]
        parts.append('<tr class="object">' + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    parts.append("</table></body></html>")
    return "\n".join(parts) + "\n"


def read_report_page(
    folder: str | os.PathLike,
    poses: Mapping[str, Mapping] | None = None,
    objects: Sequence[Mapping] | None = None,
    metrics: Mapping | None = None,
    title: str | None = None,
    notes: Sequence[str] = (),
) -> ReportPage:
    """The page of the output folder ``folder`` from its files; ``poses`` (default: read from
    ``poses.json``) and ``objects`` (default: ``report.json``'s) may be given while those
    files are not written yet.

    Raises:
        ValueError: naming the file, when ``input.png`` is missing or a picture unreadable.
    """
    out = Path(folder)
    if poses is None:
        poses = _json(out / "poses.json")
    if objects is None:
        objects = (
            _json(out / "report.json").get("objects", []) if (out / "report.json").is_file() else []
        )
    rows = object_rows(poses, objects)
    image = read_image(out / "input.png")
    h, w = image.shape[:2]
    masks = [_optional_mask(out / "masks" / f"{r.name[7:]}.png", (h, w)) for r in rows]
    crops, ccm_crops = [], []
    for r, mask in zip(rows, masks):
        ccm_png = out / "ccm" / f"{r.name[7:]}.png"
        if mask is None or not mask.any():
            crops.append(None)
            ccm_crops.append(None)
            continue
        box = crop_box_from_mask(mask, CROP_SIZE)
        crops.append(crop_image(image, box, "bilinear"))
        ccm_crops.append(
            crop_image(read_image(ccm_png), box, "nearest") if ccm_png.is_file() else None
        )
    have_masks = all(m is not None for m in masks) and masks
    return ReportPage(
        title=title or "Mira-Scene reconstruction",
        image=image,
        masks=np.stack(masks) if have_masks else None,
        rows=tuple(rows),
        overlay=_optional_image(out / "overlay.png"),
        novel=_optional_image(out / "novel.png"),
        crops=tuple(_u8(c) for c in crops),
        ccm_crops=tuple(_u8(c) for c in ccm_crops),
        metrics=metrics,
        notes=tuple(notes),
    )


def write_report_page(folder: str | os.PathLike, page: ReportPage) -> Path:
    """Write ``page`` as ``folder/report.html`` (atomically); returns its path."""
    path = Path(folder) / PAGE
    write_text_atomic(path, report_html(page))
    return path


_COLUMNS = (
    "object",
    "status",
    "correspondences",
    "inliers",
    "inlier ratio",
    "residual median",
    "residual p90",
    "inlier RMSE",
    "scale",
    "crop",
    "CCM",
)
_STYLE = (
    "body{font-family:sans-serif;margin:1.5em;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0}"
    "td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right;vertical-align:middle}"
    "th{background:#f2f2f2}td:first-child,th:first-child{text-align:left}"
    ".row{display:flex;flex-wrap:wrap;gap:1em}figure{margin:0}"
    "figcaption{text-align:center;font-size:.9em}img{image-rendering:pixelated}"
    ".ok{color:#1a7f37}.bad{color:#b42318}.note{color:#666;font-size:.9em;margin:.2em 0}"
)


def _figure(name: str, rgb: np.ndarray, size: int) -> str:
    return f"<figure>{_img(rgb, size)}<figcaption>{html.escape(name)}</figcaption></figure>"


def _img(rgb: np.ndarray, size: int) -> str:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buf, format="PNG")
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img width="{size}" alt="" src="data:image/png;base64,{data}">'


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool) or isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "nan" if not math.isfinite(v) else f"{v:.4g}"
    return html.escape(str(v))


def _u8(a: np.ndarray | None) -> np.ndarray | None:
    """0-255 values (a bilinear crop of a uint8 image is float64) as uint8."""
    if a is None:
        return None
    return np.clip(np.rint(np.asarray(a, dtype=np.float64)), 0, 255).astype(np.uint8)


def _json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from None


def _optional_image(path: Path) -> np.ndarray | None:
    return read_image(path) if path.is_file() else None


def _optional_mask(path: Path, size: tuple[int, int]) -> np.ndarray | None:
    return read_mask(path, size) if path.is_file() else None
