"""``mira-scene export``: a reconstruction folder as files a physics engine loads.

    mira-scene export OUT --mjcf [--urdf] [--dest DIR] [--preset paper|tiny] [--density 500 ...]
    mira-scene export OUT --urdf --check          also simulate 2 s and print each object's drift

OUT is a ``mira-scene reconstruct`` output folder: its objects at their adjusted poses (stage
``physics``), its floor as a static plane (a fallback under the scene when ``poses.json``
records none). ``--mjcf`` writes ``DEST/mjcf/scene.xml`` (MuJoCo), ``--urdf`` writes
``DEST/urdf/`` with one URDF per object, ``floor.urdf`` and ``scene.json`` (pybullet); DEST is
``OUT/physics`` unless given. Visual meshes, convex collision parts (CoACD where an object is
not convex), masses from the volume at ``--density`` (:mod:`mirascene.physics.export`).
``--check`` loads what was written in the simulator (``mujoco`` / ``pybullet``, the ``physics``
extra) and reports how far each object moves in 2 s under gravity.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mirascene.cli.arguments import add_config_arguments, config_from_args, positive_float
from mirascene.physics.config import ExportConfig


def register(sub) -> None:
    p = sub.add_parser(
        "export",
        help="a reconstruction as a MuJoCo MJCF or pybullet URDF scene (floor, convex parts)",
        description="Write the objects of a reconstruction folder and its floor as a MuJoCo "
        "MJCF model and / or URDF files for pybullet.",
    )
    p.add_argument("folder", metavar="OUT", help="a mira-scene reconstruct output folder")
    p.add_argument("--mjcf", action="store_true", help="write DEST/mjcf/scene.xml (MuJoCo)")
    p.add_argument("--urdf", action="store_true", help="write DEST/urdf/ (pybullet)")
    p.add_argument("--dest", metavar="DIR", help="output folder (default: OUT/physics)")
    p.add_argument(
        "--preset",
        choices=("paper", "tiny"),
        default="paper",
        help="convex decomposition: paper (up to 8 parts) or tiny (up to 4; default: paper)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="simulate what was written under gravity and print each object's drift",
    )
    p.add_argument(
        "--seconds", type=positive_float, default=2.0, help="simulated time of --check (default: 2)"
    )
    add_config_arguments(p, ExportConfig, "export")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mirascene.physics.config import export_preset
    from mirascene.physics.export import export_folder

    if not (args.mjcf or args.urdf):
        raise ValueError("give --mjcf, --urdf or both")
    folder = Path(args.folder)
    dest = Path(args.dest) if args.dest else folder / "physics"
    cfg = config_from_args(export_preset(args.preset), args)
    done = export_folder(folder, dest, mjcf=args.mjcf, urdf=args.urdf, config=cfg)
    floor = "the fitted floor" if done.floor == "fitted" else "a fallback floor (none fitted)"
    for path in (done.mjcf, done.urdf):
        if path is not None:
            print(f"mira-scene export: {done.objects} objects on {floor} -> {path}")
    if args.check:
        _check(done, args.seconds)
    return 0


def _check(done, seconds: float) -> None:
    from mirascene.physics.simulate import simulate_mjcf, simulate_urdf

    runs = []
    if done.mjcf is not None:
        runs.append(("mujoco", simulate_mjcf(done.mjcf, seconds)))
    if done.urdf is not None:
        runs.append(("pybullet", simulate_urdf(done.urdf.parent, seconds)))
    for engine, drift in runs:
        for name, t, r in zip(drift.names, drift.translation, drift.rotation_deg):
            print(f"{engine}: {name} moved {t:.4f} and turned {r:.2f} deg in {seconds:g} s")
        print(
            f"{engine}: largest drift {drift.max_translation:.4f} "
            f"and {drift.max_rotation_deg:.2f} deg"
        )
