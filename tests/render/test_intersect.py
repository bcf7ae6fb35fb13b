"""The renderer's Embree intersectors: one shared device for every scene."""

import numpy as np


def test_many_live_meshes_share_one_embree_device():
    """1,500 meshes with live Embree scenes (trimesh's own intersectors, a device each, crashed
    embreex at ~1,000): every cast still hits, and the face agrees with trimesh's own
    intersector (its device per scene, for three of them)."""
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from mirascene.render.intersect import _intersector

    base = trimesh.creation.icosphere(subdivisions=1)
    origin, direction = np.array([[0.05, 0.02, -5.0]]), np.array([[0.0, 0.0, 1.0]])
    alive = []
    for i in range(1500):
        mesh = trimesh.Trimesh(base.vertices + (0.0, 0.0, 1e-3 * i), base.faces, process=False)
        hit = _intersector(mesh).intersects_first(origin, direction)
        alive.append(mesh)
        if i % 500 == 0:
            assert hit[0] == RayMeshIntersector(mesh).intersects_first(origin, direction)[0]
        assert hit[0] >= 0
    assert _intersector(alive[0]) is alive[0].ray  # cached on the mesh
