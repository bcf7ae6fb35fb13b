"""An index entry whose ``file`` is not a file of its data directory (absolute, ``..``, a link
out of it, not a string) is a one-line error naming the index line; the sample is never read
from elsewhere."""

from __future__ import annotations

import os

import numpy as np
import pytest
from test_shards import make_sample

from mirascene.data.dataset import SampleDataset
from mirascene.data.shards import load_sample, read_index, write_index, write_manifest, write_sample

OUTSIDE = ["/etc/passwd", "../outside.npz", "samples/../../outside.npz", "samples\\x.npz", 3, ""]


@pytest.fixture
def root(tmp_path):
    """A data directory of one sample, and a sample file outside it."""
    root = tmp_path / "data"
    write_manifest(root, {"kind": "objects"})
    entry = write_sample(root, "obj-0000000-00", make_sample())
    write_index(root, [entry], 0, 1)
    write_sample(tmp_path, "outside", make_sample(1))  # tmp_path/samples/outside.npz
    os.replace(tmp_path / "samples" / "outside.npz", tmp_path / "outside.npz")
    return root


@pytest.mark.parametrize("rel", OUTSIDE)
def test_an_entry_naming_a_file_outside_its_folder_is_refused(root, rel):
    (entry,) = read_index(root)
    write_index(root, [{**entry, "file": rel}], 0, 1)
    with pytest.raises(ValueError, match=r"00000-of-00001\.jsonl:1: index entry") as err:
        read_index(root)
    assert "\n" not in str(err.value) and repr(rel) in str(err.value)
    with pytest.raises(ValueError, match="index entry 'obj-0000000-00'"):
        load_sample(root, {**entry, "file": rel})  # entries given by hand are checked too
    with pytest.raises(ValueError, match="index entry"):
        SampleDataset(root)


def test_a_link_out_of_the_folder_is_refused(root):
    (entry,) = read_index(root)
    (root / "samples" / "link.npz").symlink_to(root.parent / "outside.npz")
    write_index(root, [{**entry, "file": "samples/link.npz"}], 0, 1)
    with pytest.raises(ValueError, match="leads outside its data directory"):
        read_index(root)


def test_entries_inside_the_folder_still_load(root):
    (entry,) = read_index(root)
    np.testing.assert_array_equal(load_sample(root, entry).image, make_sample().image)
    write_index(root, [{**entry, "file": "./samples/obj-0000000-00.npz"}], 0, 1)
    (again,) = read_index(root)
    np.testing.assert_array_equal(load_sample(root, again).image, make_sample().image)
