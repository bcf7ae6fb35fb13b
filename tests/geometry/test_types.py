"""Stage types: Sim3 algebra and atomic writes."""

import numpy as np
import pytest

from mirascene.formats.atomic import write_text_atomic
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import Sim3


def test_sim3_matrix_inverse_and_split():
    rng = np.random.default_rng(0)
    t = Sim3(3.0, random_rotation(rng), rng.standard_normal(3))
    p = rng.standard_normal((10, 3))
    homo = np.c_[p, np.ones(10)] @ t.matrix.T
    np.testing.assert_allclose(homo[:, :3], t.apply(p), atol=1e-12)
    np.testing.assert_allclose(t.inverse().apply(t.apply(p)), p, atol=1e-12)
    back = Sim3.from_matrix(t.matrix)
    assert back.scale == pytest.approx(3.0)
    np.testing.assert_allclose(back.rotation, t.rotation, atol=1e-12)
    with pytest.raises(ValueError, match="det"):
        Sim3.from_matrix(np.diag([1.0, 1.0, -1.0, 1.0]))


def test_atomic_write_leaves_only_the_file(tmp_path):
    target = tmp_path / "sub" / "out.json"
    write_text_atomic(target, "{}")
    write_text_atomic(target, '{"a": 1}')
    assert target.read_text() == '{"a": 1}'
    assert [p.name for p in target.parent.iterdir()] == ["out.json"]


def test_atomic_write_follows_the_umask(tmp_path):
    import os

    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o644
