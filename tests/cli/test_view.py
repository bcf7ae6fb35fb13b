"""``mira-scene view``: the viewer of an oracle reconstruction made here, drawn by a real
headless Chromium (the objects' pixels are drawn, hiding one changes its pixels), its server
on the loopback address only, the command's URL line and Ctrl-C, and a missing ``viser``."""

from __future__ import annotations

import importlib.util
import io
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from headless_browser import CHROMIUM, HeadlessBrowser
from PIL import Image
from scipy.ndimage import binary_dilation, binary_erosion

import mirascene.cli.app as cli
from mirascene.cli import main
from mirascene.formats.images import read_mask

needs_viser = pytest.mark.skipif(
    importlib.util.find_spec("viser") is None, reason="viser is not installed (the viewer extra)"
)
WIDTH, HEIGHT = 1200, 384
"""Browser window: the input camera's image spans the middle ``HEIGHT`` x ``HEIGHT`` square,
clear of viser's panel (right) and its notification (top left)."""


@pytest.fixture(scope="module")
def recon(source, tmp_path_factory):
    """An oracle reconstruction of the generated case (``source`` of conftest.py)."""
    case_dir = source[0]
    out = tmp_path_factory.mktemp("view") / "out"
    assert main(["reconstruct", str(case_dir), "--oracle", "--out", str(out)]) == 0
    return out


def _screen_points(mask: np.ndarray, camera) -> tuple[np.ndarray, np.ndarray]:
    """Window pixel (row, col) of the centres of the ``mask`` pixels, seen through the input
    camera (viser's vertical fov = the camera's, the image centred in the window)."""
    (fx, _, cx), (_, fy, cy) = camera.intrinsics[:2]
    i, j = np.nonzero(mask)
    s = HEIGHT / camera.height
    rows = HEIGHT / 2 + (i + 0.5 - cy) * s
    cols = WIDTH / 2 + (j + 0.5 - cx) * s * fy / fx
    return np.rint(rows - 0.5).astype(int), np.rint(cols - 0.5).astype(int)


def _rgb(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)


def _poll(browser, done, timeout: float = 45.0) -> np.ndarray:
    """Screenshots until ``done(rgb)`` holds and the next one is the same (viser streams the
    scene and fades nodes in; software GL is slow); the last one at ``timeout`` s."""
    deadline, last = time.monotonic() + timeout, None
    while True:
        shot = _rgb(browser.screenshot())
        if last is not None and np.array_equal(shot, last) and done(shot):
            return shot
        if time.monotonic() > deadline:
            return shot
        last = shot
        time.sleep(0.3)


@needs_viser
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_the_browser_draws_the_objects_and_hiding_one_changes_its_pixels(recon):
    from mirascene.vis.view_data import load_view
    from mirascene.vis.viewer import Viewer

    view = load_view(recon)
    names = [o.name for o in view.objects]
    masks = np.stack([read_mask(recon / "masks" / f"{n[7:]}.png") for n in names])
    inner = np.stack([binary_erosion(m, iterations=1) for m in masks])
    anywhere = binary_dilation(masks.any(0), iterations=3)
    assert view.camera is not None and all(inner.any((1, 2)))
    viewer = Viewer(view, port=0, camera="input")
    try:
        for h in viewer.points.values():  # the meshes alone, on the background
            h.visible = False
        viewer.server.scene.configure_environment_map(None)  # its PMREM is slow in software GL
        with HeadlessBrowser(width=WIDTH, height=HEIGHT) as browser:
            browser.open(viewer.url)
            background = np.array([255, 255, 255])
            at = [_screen_points(m, view.camera) for m in inner]
            empty = _screen_points(~anywhere, view.camera)

            def drawn(shot, k):
                return (np.abs(shot[at[k]] - background).sum(-1) > 40).mean()

            # 90%: thin parts (a lamp's pole) are a pixel wide in the eroded mask
            shot = _poll(browser, lambda s: min(drawn(s, k) for k in range(len(names))) > 0.9)
            # left of the image, below the notification, above the axes: nothing drawn
            assert (np.abs(shot[180:320, :300] - background).sum(-1) <= 40).all()
            for k, name in enumerate(names):
                assert drawn(shot, k) > 0.9, f"{name}: {drawn(shot, k):.0%} of its pixels drawn"
            # away from every object: the background (so the objects are where they project)
            assert (np.abs(shot[empty] - background).sum(-1) <= 40).mean() > 0.98

            k = int(np.argmax(inner.sum((1, 2))))  # hide the largest object
            viewer.meshes[names[k]].visible = False
            mine = at[k]

            def changed(s):
                return (np.abs(s[mine] - shot[mine]).sum(-1) > 40).mean()

            after = _poll(browser, lambda s: changed(s) > 0.9)
            assert changed(after) > 0.9, f"hiding {names[k]} changed {changed(after):.0%}"
            others = binary_erosion(masks.any(0) & ~binary_dilation(masks[k], iterations=3))
            rest = _screen_points(others, view.camera)  # the other objects stay as they were
            assert (np.abs(after[rest] - shot[rest]).sum(-1) <= 40).mean() > 0.98
    finally:
        viewer.close()


def _listening(port: int) -> list[str]:
    """The local addresses of the LISTEN sockets on ``port`` (Linux's /proc/net/tcp{,6})."""
    found = []
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        path = Path(table)
        if not path.is_file():
            continue
        for line in path.read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.split(":")
            if state != "0A" or int(hex_port, 16) != port:
                continue
            raw = b"".join(
                struct.pack("<I", int(addr[i : i + 8], 16)) for i in range(0, len(addr), 8)
            )
            found.append(socket.inet_ntop(socket.AF_INET6 if v6 else socket.AF_INET, raw))
    return found


def _own_addresses() -> set[str]:
    """IPv4 addresses of this machine other than loopback (none: no network interface)."""
    found = set()
    try:
        import psutil

        for addrs in psutil.net_if_addrs().values():
            found |= {a.address for a in addrs if a.family == socket.AF_INET}
    except ImportError:
        pass
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:  # the route's source address; a UDP connect sends nothing
            s.connect(("192.0.2.1", 9))
            found.add(s.getsockname()[0])
        except OSError:
            pass
    return {a for a in found if not a.startswith("127.") and a != "0.0.0.0"}


@needs_viser
def test_the_server_listens_on_the_loopback_address_only(recon):
    from mirascene.vis.view_data import load_view
    from mirascene.vis.viewer import Viewer

    viewer = Viewer(load_view(recon), port=0)
    try:
        port = viewer.port
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        if Path("/proc/net/tcp").is_file():
            assert _listening(port) and set(_listening(port)) == {"127.0.0.1"}, _listening(port)
        others = _own_addresses()
        if not others and not Path("/proc/net/tcp").is_file():
            pytest.skip("no other address to try and no /proc/net/tcp to read")
        for address in others:
            with pytest.raises(OSError):  # refused: nothing listens there
                socket.create_connection((address, port), timeout=3).close()
    finally:
        viewer.close()


def test_the_default_host_is_loopback():
    args = cli.build_parser(["view"]).parse_args(["view", "OUT"])
    assert args.host == "127.0.0.1"


@needs_viser
def test_the_command_prints_its_url_and_stops_on_ctrl_c(recon):
    proc = subprocess.Popen(
        [sys.executable, "-m", "mirascene.cli", "view", str(recon), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal: a test run started in the background (nohup ... &) hands its
        # children SIGINT ignored, and Python then installs no Ctrl-C handler
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")))
    reader.start()
    try:
        deadline, url = time.monotonic() + 60, None
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            found = [re.search(r" at (http://127\.0\.0\.1:\d+) ", line) for line in lines]
            url = next((m.group(1) for m in found if m), None)
            time.sleep(0.1)
        assert url is not None, (lines, proc.poll())
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(5)
    assert proc.returncode == 0, err
    assert err.strip().splitlines() == ["mira-scene view: stopped"], err
    assert len(lines) == 1 and re.search(r": \d+ of \d+ objects of ", lines[0]), lines


def test_a_missing_viser_is_one_line(recon, monkeypatch, capsys):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)
    monkeypatch.setitem(sys.modules, "viser", None)  # import viser raises ImportError
    assert main(["view", str(recon)]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("mira-scene view: error: ") and "pip install 'mirascene[viewer]'" in err
    assert "Traceback" not in err
