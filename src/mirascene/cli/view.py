"""``mira-scene view``: an interactive 3D viewer of a reconstruction or a case, in the browser.

    mira-scene view OUT [--case CASE] [--host 127.0.0.1] [--port 8080] [--camera overview|input]
    mira-scene view CASE                       a case folder's ground truth alone

OUT is a ``mira-scene reconstruct`` output folder: its posed meshes (each toggled and
selectable, with status, inliers and pose in the panel), the point map coloured by the image,
the camera frustum with the image, each object's CCM as colours on its points, the floor when
``poses.json`` records one, and with ``--case`` (the case folder it was reconstructed from;
the output folder does not record its input) the ground truth as a switchable overlay. The
viewer (:mod:`mirascene.vis.viewer`, on ``viser``: ``pip install 'mirascene[viewer]'``) binds
127.0.0.1 unless ``--host`` says otherwise, prints its URL and runs until Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    p = sub.add_parser(
        "view",
        help="interactive 3D viewer of a reconstruction folder or a case folder (viser)",
        description="Serve an interactive 3D view of OUT (a reconstruction) or CASE (its "
        "ground truth) to the browser, until Ctrl-C.",
    )
    p.add_argument("folder", metavar="OUT|CASE", help="a reconstruction folder or a case folder")
    p.add_argument(
        "--case", metavar="CASE", help="the case OUT was reconstructed from: its ground truth"
    )
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1, this machine)"
    )
    p.add_argument("--port", type=int, default=8080, help="port (default: 8080; 0: any free)")
    p.add_argument(
        "--camera",
        choices=("overview", "input"),
        default="overview",
        help="start view: above and beside the input camera (overview), or through it (input)",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    from mirascene.vis.view_data import load_view
    from mirascene.vis.viewer import Viewer, import_viser

    import_viser()  # a missing extra is reported before any file is read
    view = load_view(args.folder, case=args.case)
    viewer = Viewer(view, host=args.host, port=args.port, camera=args.camera)
    try:
        placed = sum(o.mesh is not None for o in view.objects)
        what = f"{placed} of {len(view.objects)} objects" if view.objects else "ground truth"
        print(f"mira-scene view: {what} of {args.folder} at {viewer.url} (Ctrl-C stops)")
        sys.stdout.flush()
        viewer.serve_forever()
    except KeyboardInterrupt:
        print("mira-scene view: stopped", file=sys.stderr)
    finally:
        viewer.close()
    return 0
