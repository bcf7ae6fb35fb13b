"""Shared test settings: hypothesis without deadlines, and torch on one intra-op thread (CI
machines have two busy cores)."""

import sys

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci")


@pytest.fixture(autouse=True)
def single_thread():
    """One intra-op torch thread for tests that use torch: the tensors are small, and with a
    busy second core every OpenMP barrier (slow_conv3d above all) gets many times slower."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def generated_case(tmp_path_factory):
    """One generated case folder shared by the whole run (tiny data preset, 128 px, procedural
    objects, seed 3); read it, never write into it (copy it first)."""
    from mirascene.assets import AssetLibrary
    from mirascene.data.config import data_preset
    from mirascene.data.generate import generate
    from mirascene.formats.cases import find_cases

    out = tmp_path_factory.mktemp("generated_case")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", out, 1, data_preset("tiny"), library, seed=3, progress=False)
    return find_cases(out / "cases")[0]
