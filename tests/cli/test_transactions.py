"""``mira-scene reconstruct`` replaces its ``--out`` folder as one set: files of an earlier run
that a rerun does not write are gone (the issue's ``--fov 1e-300`` rerun, where every object
fails), the stage cache is kept, a failed or interrupted run leaves the folder byte for byte as
it was, and what a killed run left beside the folder is undone by the next run."""

import json
import shutil
import uuid

import pytest

from mirascene.cli import main
from mirascene.formats.manifest import check_folder, folder_files
from mirascene.reconstruction.stages import STAGES

pytestmark = pytest.mark.usefixtures("model")  # the oracle predicts (conftest.py)


def _args(files, out, camera=("--intrinsics", "K.npy")):
    masks = sorted(str(p) for p in files.glob("mask_*.png"))
    flag, value = camera
    value = str(files / value) if flag == "--intrinsics" else value
    return [
        "reconstruct",
        *("--image", str(files / "scene.png"), "--masks", *masks),
        *("--depth", str(files / "depth.npy"), flag, value),
        *("--ccm-resolution", "64", "--out", str(out)),
    ]


def _snapshot(folder):
    """Every file under ``folder`` (hidden ones and the cache included) and its bytes."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _hidden_beside(out):
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _statuses(out):
    return [p["status"] for p in json.loads((out / "poses.json").read_text()).values()]


def test_a_rerun_where_every_object_fails_leaves_none_of_the_old_outputs(source, files):
    case_dir, case, _ = source
    out = files / "pred" / case_dir.name
    assert main(_args(files, out)) == 0
    n = len(case.masks)
    assert _statuses(out) == ["ok"] * n and (out / "scene.glb").is_file()
    assert len(list((out / "objects").glob("*.glb"))) == n
    old = _snapshot(out)
    assert main(_args(files, out, camera=("--fov", "1e-300"))) == 0  # the rerun
    assert "ok" not in _statuses(out)
    assert not (out / "scene.glb").exists() and not (out / "objects").exists()
    new = _snapshot(out)
    for rel in ("pcm.npy", *(f"ccm/{k:03d}.npy" for k in range(n))):  # rewritten, not left
        assert rel in new
    assert new["pcm.npy"] != old["pcm.npy"]
    report = json.loads((out / "report.json").read_text())
    outputs = {r for r in new if not r.startswith("stages/") and r != "report.json"}
    assert outputs == set(report["run"]["files"]) == set(folder_files(out)) - {"report.json"}
    assert check_folder(out) == report["run"]["id"]
    assert report["stages"]["crop"]["cached"] == list(range(n))
    # the depth changed: the model reads it (the crop's point map), so predict runs again
    assert all(report["stages"][s]["computed"] == list(range(n)) for s in ("predict", "correspond"))
    assert _hidden_beside(out) == []


@pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
def test_a_run_that_fails_mid_write_leaves_out_byte_identical(files, monkeypatch, error):
    out = files / "out"
    assert main(_args(files, out)) == 0
    before = _snapshot(out)
    assert any(r.startswith("stages/") for r in before)
    import mirascene.reconstruction.outputs

    real, calls = mirascene.reconstruction.outputs._png, []

    def fails_second(path, rgb):
        calls.append(path)
        if len(calls) == 2:
            raise error
        real(path, rgb)

    monkeypatch.setattr(mirascene.reconstruction.outputs, "_png", fails_second)
    args = _args(files, out, camera=("--fov", "50"))  # other inputs: new cache entries too
    try:
        rc = main(args)
    except KeyboardInterrupt:  # main may pass Ctrl-C on or turn it into an exit status
        rc = 130
    assert rc != 0
    assert len(calls) == 2 and _snapshot(out) == before
    assert _hidden_beside(out) == []


def test_a_killed_swap_is_put_back_and_stale_folders_are_cleaned(files, monkeypatch):
    out = files / "out"
    assert main(_args(files, out)) == 0
    before = _snapshot(out)
    # killed between the swap's two renames: no OUT, the old set in .out.old-*, a stale .tmp
    out.rename(files / f".out.old-{uuid.uuid4().hex}")
    stale = files / f".out.tmp-{uuid.uuid4().hex}"
    (stale / "ccm").mkdir(parents=True)
    (stale / "ccm" / "000.npy").write_bytes(b"half written")
    import mirascene.reconstruction.outputs

    def boom(*args, **kwargs):
        raise OSError("no space left")

    with monkeypatch.context() as m:
        m.setattr(mirascene.reconstruction.outputs, "write_scene_glb", boom)
        assert main(_args(files, out)) == 1  # this run fails, after the recovery
    assert _snapshot(out) == before and _hidden_beside(out) == []
    (out / "stages" / f".manifest.json.{uuid.uuid4().hex}.tmp").write_bytes(b"")  # a kill's
    assert main(_args(files, out)) == 0
    assert not [p for p in (out / "stages").iterdir() if p.name.endswith(".tmp")]
    assert _snapshot(out) == before | {"report.json": _snapshot(out)["report.json"]}


def test_a_killed_runs_cache_entries_are_reused(files):
    done = files / "done"
    assert main(_args(files, done)) == 0
    out = files / "out"
    shutil.copytree(done / "stages", files / f".out.tmp-{uuid.uuid4().hex}" / "stages")
    assert main(_args(files, out)) == 0
    report = json.loads((out / "report.json").read_text())
    assert all(report["stages"][s]["computed"] == [] for s in STAGES)
    assert (out / "poses.json").read_bytes() == (done / "poses.json").read_bytes()
    assert _hidden_beside(out) == []


def test_a_folder_that_is_no_reconstruction_is_never_replaced(files, capsys):
    out = files / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(_args(files, out)) == 1
    assert "not a reconstruction folder" in capsys.readouterr().err
    assert _snapshot(out) == {"notes.txt": b"keep me"} and _hidden_beside(out) == []
