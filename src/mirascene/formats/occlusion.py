"""``CASE/gt/occlusion.json``: the occlusion rate of every object of a case.

::

    {"definition": "1 - visible / amodal pixels",
     "objects": {"object_000": 0.0, "object_001": 0.4375, ...}}

The occlusion of object ``k`` is ``o_k = 1 - |V_k| / |A_k|``, with ``V_k`` its visible mask (the
case's ``input/mask_k.png``) and ``A_k`` its amodal mask (the pixels it covers when rendered
alone), both counted inside the image; ``o_k = 0`` when ``A_k`` is empty. The data engine writes
the file (:func:`mirascene.data.views.occlusion_rates`); cases without it (older ones, the
release's) read as None, and the evaluation then puts their objects in no occlusion bucket.
"""

from __future__ import annotations

import json
import math
import numbers
from pathlib import Path

OCCLUSION_FILE = "occlusion.json"
"""Name of the file inside ``CASE/gt/``."""
DEFINITION = "1 - visible / amodal pixels"


def occlusion_json(values) -> str:
    """The file's text for the per-object rates ``values`` (mask order)."""
    objects = {f"object_{k:03d}": float(v) for k, v in enumerate(check_rates(values, "occlusion"))}
    return json.dumps({"definition": DEFINITION, "objects": objects}, indent=2)


def read_occlusion(path: str | Path, count: int) -> tuple[float, ...] | None:
    """The ``count`` rates of ``path`` in mask order; None when the file does not exist.

    Raises:
        ValueError: naming the file, when it is not JSON, lacks an object ``object_000`` ..
            ``object_{count-1}``, or holds a rate that is not a number in ``[0, 1]``.
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        objects = record["objects"]
        values = [objects[f"object_{k:03d}"] for k in range(count)]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not an occlusion file of {count} objects ({err!r})") from None
    return check_rates(values, str(path))


def check_rates(values, name: str) -> tuple[float, ...]:
    """``values`` as a tuple of floats, each a number in ``[0, 1]`` (else ValueError)."""
    out = []
    for v in values:
        ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
        if not (ok and 0.0 <= v <= 1.0):
            raise ValueError(f"{name}: occlusion rates must be numbers in [0, 1], got {v!r}")
        out.append(float(v))
    return tuple(out)


__all__ = ["DEFINITION", "OCCLUSION_FILE", "check_rates", "occlusion_json", "read_occlusion"]
