"""``OUT/report.html``: self-contained (no ``http``, every ``src`` a ``data:`` URI, no script or
link), well-formed HTML, one table row per object of ``poses.json`` (the failed one too) with
its status and inliers, pictures that decode to the folder's own images, escaped text."""

from __future__ import annotations

import base64
import io
import json
from html.parser import HTMLParser

import numpy as np
from PIL import Image

from mirascene.vis.colors import INSTANCE_COLOURS
from mirascene.vis.report_page import ObjectRow, ReportPage, report_html

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "wbr"}


class PageParser(HTMLParser):
    """Tags, attributes, the object rows' cell texts, and every nesting error."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.tags: list[str] = []
        self.attrs: list[tuple[str, str]] = []
        self.rows: list[list[str]] = []
        self._object_row = False
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [(k, v or "") for k, v in attrs]
        if tag == "tr":
            self._object_row = ("class", "object") in attrs
            if self._object_row:
                self.rows.append([])
        if tag == "td" and self._object_row:
            self._cell = []
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
            return
        self.stack.pop()
        if tag == "td" and self._cell is not None:
            self.rows[-1].append("".join(self._cell).strip())
            self._cell = None
        if tag == "tr":
            self._object_row = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _parse(text: str) -> PageParser:
    p = PageParser()
    p.feed(text)
    p.close()
    return p


def _check_self_contained(text: str, p: PageParser) -> None:
    assert "http" not in text.lower()
    srcs = [v for k, v in p.attrs if k == "src"]
    assert srcs and all(v.startswith("data:image/png;base64,") for v in srcs)
    assert not [v for k, v in p.attrs if k in ("href", "action", "srcset", "poster")]
    assert not {"script", "link", "iframe", "object", "embed"} & set(p.tags)
    assert "url(" not in text  # no style sheet reference either


def _png(src: str) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))))


def test_the_page_of_a_reconstruction_with_a_failed_object(failed_recon, failed_name):
    text = (failed_recon / "report.html").read_text(encoding="utf-8")
    p = _parse(text)
    assert not p.errors and not p.stack, (p.errors, p.stack)
    assert p.tags[0] == "html" and "body" in p.tags and "title" in p.tags
    _check_self_contained(text, p)

    poses = json.loads((failed_recon / "poses.json").read_text())
    names = sorted(k for k in poses if k.startswith("object_"))
    assert [r[0] for r in p.rows] == names  # one row per object, in order
    failed = failed_name
    for row, name in zip(p.rows, names):
        entry = poses[name]
        assert row[1].startswith(entry["status"]), (name, row[1])
        assert row[3] == ("" if entry.get("inliers") is None else str(entry["inliers"]))
    assert poses[failed]["status"] == "failed" and poses[failed]["message"]
    assert poses[failed]["message"][:40] in p.rows[names.index(failed)][1]
    assert all(poses[n]["status"] == "ok" for n in names if n != failed)
    assert f"{len(names) - 1} of {len(names)} objects placed" in text

    # the first picture is the input image itself, losslessly
    first = next(v for k, v in p.attrs if k == "src")
    assert np.array_equal(_png(first), np.asarray(Image.open(failed_recon / "input.png")))


def _page(**kw) -> ReportPage:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    masks = np.zeros((2, 24, 32), bool)
    masks[0, 2:10, 3:12] = True
    rows = (
        ObjectRow("object_000", "ok", correspondences=50, inliers=40, inlier_ratio=0.8),
        ObjectRow("object_001", "failed", message="<b>bad</b> & http://x"),
    )
    base = dict(title="t <i>", image=image, masks=masks, rows=rows, crops=(image[:8, :8], None))
    return ReportPage(**(base | kw))


def test_text_is_escaped_and_metrics_are_listed():
    page = _page(metrics={"CD": 0.0123456, "FS@0.1": 0.5, "count": 3})
    text = report_html(page)
    p = _parse(text)
    assert not p.errors and not p.stack
    assert "b" not in p.tags and "i" not in p.tags  # the message and title stay text
    assert "&lt;b&gt;bad&lt;/b&gt; &amp;" in text
    assert [r[:5] for r in p.rows] == [
        ["object_000", "ok", "50", "40", "0.8"],
        ["object_001", "failed<b>bad</b> & http://x", "", "", ""],
    ]
    for value in ("0.01235", "0.5", "3"):
        assert f"<td>{value}</td>" in text
    # the input, then the masks picture: mask 0 painted in the first instance colour
    pics = [_png(v).astype(float) for k, v in p.attrs if k == "src"]
    assert np.array_equal(pics[0], page.image)
    near = np.abs(pics[1] - INSTANCE_COLOURS[0]).sum(-1)
    assert near[page.masks[0]].max() < near[~page.masks.any(0)].min()


def test_a_page_without_scores_has_no_metrics_table():
    text = report_html(_page())
    assert "Metrics" not in text and len(_parse(text).rows) == 2
