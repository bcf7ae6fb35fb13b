"""Ray-cast renderer: rays, exact CCMs, analytic depth and silhouettes, masks, Open3D agreement."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from render_scenes import canonical_mesh, random_scene, small_camera

from mirascene.assets.types import PosedObject
from mirascene.geometry.camera import project_points, unproject_depth
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render import (
    Background,
    camera_rays,
    cast,
    ground_plane,
    level_camera_pose,
    render,
    render_depth,
)


def quad(z: float, half: float = 10.0, flip: bool = False) -> trimesh.Trimesh:
    """A square in the plane ``Z = z`` (camera frame), wound counter-clockwise seen from +Z."""
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return trimesh.Trimesh(v, f[:, ::-1] if flip else f, process=False)


def test_camera_rays_pass_through_pixel_centres():
    cam = PinholeCamera.from_fov(1.1, 7, 5)
    origins, dirs = camera_rays(cam)
    assert origins.shape == dirs.shape == (35, 3)
    assert not origins.any()
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, rtol=1e-12)
    assert (dirs[:, 2] < 0).all()
    proj = project_points(dirs, cam.intrinsics)
    i, j = np.divmod(np.arange(35), 7)  # row-major
    np.testing.assert_allclose(proj.uv, np.stack([j + 0.5, i + 0.5], 1), atol=1e-12)


@pytest.mark.parametrize("strategy", ["combined", "instanced"])
@pytest.mark.parametrize("seed", range(4))
def test_ccm_maps_exactly_onto_the_point_map(seed, strategy):
    """(a) s R C(u) + t == unproject(depth) on every valid pixel, and the inverse-Sim3 CCM
    equals barycentric interpolation of the canonical vertices."""
    rng = np.random.default_rng(seed)
    cam = small_camera()
    objects = random_scene(rng, 4, cam)
    res = render(objects, cam, strategy=strategy)
    pcm = res.pcm
    assert res.ccm_valid.any(axis=(1, 2)).sum() >= 2
    size = np.ptp(pcm[np.isfinite(pcm[..., 0])], axis=0).max()
    for k, obj in enumerate(objects):
        valid = res.ccm_valid[k]
        assert not res.ccm[k][~valid].any()
        mapped = obj.pose.apply(res.ccm[k][valid].astype(np.float64))
        err = np.linalg.norm(mapped - pcm[valid], axis=1)
        assert err.max(initial=0) <= 1e-4 * size
    hits = cast(objects, cam, strategy=strategy)
    for k, obj in enumerate(objects):
        sel = hits.item == k
        corners = np.asarray(obj.mesh.vertices)[np.asarray(obj.mesh.faces)[hits.face[sel]]]
        bary_ccm = np.einsum("nk,nkc->nc", hits.barycentric[sel], corners)
        inv_ccm = obj.pose.inverse().apply(hits.points[sel])
        np.testing.assert_allclose(bary_ccm, inv_ccm, atol=1e-9)
        assert hits.barycentric[sel].min(initial=0) > -1e-5


def test_sphere_depth_and_silhouette_match_analytic_values():
    """(b) unit sphere at distance D: centre depth D - 1, mask area pi (f tan asin(1/D))^2."""
    cam = PinholeCamera.from_fov(np.deg2rad(40.0), 201, 201)  # odd: a pixel centre on the axis
    distance = 5.0
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[96, 96])  # pole vertex at +Z
    res = render([PosedObject(sphere, Sim3(1.0, np.eye(3), [0.0, 0.0, -distance]))], cam)
    assert res.depth[100, 100] == pytest.approx(distance - 1.0, abs=1e-6)
    rho = cam.intrinsics[0, 0] * np.tan(np.arcsin(1.0 / distance))
    assert res.masks[0].sum() == pytest.approx(np.pi * rho**2, rel=0.02)
    np.testing.assert_array_equal(res.amodal[0], res.masks[0])
    # flat normal of a pole facet: tilted by half a latitude step, pi / 192
    assert res.normals[100, 100] @ [0, 0, 1] == pytest.approx(1.0, abs=1 - np.cos(np.pi / 96))


@pytest.mark.parametrize("flip", [False, True])
def test_plane_facing_the_camera(flip):
    """(c) constant depth and normals (0, 0, 1), whichever way the faces are wound."""
    cam = small_camera()
    res = render([PosedObject(quad(-3.0, flip=flip), Sim3.identity())], cam)
    assert res.masks[0].all()
    np.testing.assert_allclose(res.depth, 3.0, rtol=1e-7)
    np.testing.assert_allclose(res.normals, np.broadcast_to([0, 0, 1], res.normals.shape))
    np.testing.assert_allclose(res.ccm[0][..., 2], -3.0, rtol=1e-7)
    np.testing.assert_allclose(
        res.pcm, unproject_depth(np.full((96, 128), 3.0), cam.intrinsics), rtol=1e-6
    )


def test_masks_disjoint_inside_amodal_and_occlusion_grows_amodal():
    """(d) visible masks are disjoint and inside the amodal ones; an occluded object's amodal
    mask is larger than its visible mask."""
    cam = small_camera()
    rng = np.random.default_rng(7)
    front = PosedObject(canonical_mesh(rng, "box"), Sim3(1.0, np.eye(3), [-0.4, 0.0, -3.0]))
    back = PosedObject(canonical_mesh(rng, "icosphere"), Sim3(1.5, np.eye(3), [0.0, 0.0, -5.0]))
    res = render([front, back], cam)
    masks = res.masks
    assert (masks.sum(axis=0) <= 1).all()
    assert not (masks & ~res.amodal).any()
    assert res.amodal[1].sum() > masks[1].sum() > 0
    np.testing.assert_array_equal(res.amodal[0], masks[0])  # nothing in front of it
    for seed in range(3):  # random scenes
        scene = random_scene(np.random.default_rng(100 + seed), 5, cam)
        r = render(scene, cam)
        assert (r.masks.sum(axis=0) <= 1).all() and not (r.masks & ~r.amodal).any()
        np.testing.assert_array_equal(r.ccm_valid, r.masks)
    off = render([front, back], cam, amodal=False)
    assert off.amodal.shape == (2, 96, 128) and not off.amodal.any()
    np.testing.assert_array_equal(off.depth, res.depth)


def test_ccm_stays_in_the_canonical_cube():
    """(e) meshes whose bounding box is exactly [-0.5, 0.5]^3 along their longest side give
    CCMs inside the cube up to float32 rounding of silhouette hits (1e-6)."""
    cam = small_camera()
    for seed in range(3):
        res = render(random_scene(np.random.default_rng(seed), 5, cam), cam)
        values = res.ccm[res.ccm_valid]
        assert len(values) > 100
        assert np.abs(values).max() <= 0.5 + 1e-6


def test_environment_occludes_but_has_no_instance():
    cam = small_camera()
    obj = PosedObject(quad(-5.0, half=0.8), Sim3.identity(), color=np.array([1.0, 0.0, 0.0]))
    wall = PosedObject(quad(-4.0, half=0.5), Sim3.identity())  # in front, covers the centre
    res = render([obj], cam, environment=[wall])
    centre = (48, 64)
    assert res.instance[centre] == -1 and res.depth[centre] == pytest.approx(4.0)
    assert res.amodal[0][centre] and not res.masks[0][centre]
    assert res.masks[0].any() and not res.ccm[0][centre].any()
    np.testing.assert_allclose(res.normals[centre], [0, 0, 1], atol=1e-7)


def test_empty_scene_and_misses():
    cam = small_camera()
    res = render([], cam, background=Background.plain((0.2, 0.4, 0.6)))
    assert res.ccm.shape == (0, 96, 128, 3) and res.amodal.shape == (0, 96, 128)
    assert (res.depth == 0).all() and (res.instance == -1).all() and not res.normals.any()
    np.testing.assert_allclose(res.rgb, np.broadcast_to([0.2, 0.4, 0.6], res.rgb.shape))
    assert np.isnan(res.pcm).all()
    behind = PosedObject(quad(3.0), Sim3.identity())  # behind the camera: never hit
    assert (render_depth([behind], cam).depth == 0).all()


def test_render_depth_equals_the_full_render():
    cam = small_camera()
    objects = random_scene(np.random.default_rng(3), 4, cam)
    full, fast = render(objects, cam), render_depth(objects, cam)
    np.testing.assert_array_equal(full.depth, fast.depth)
    np.testing.assert_array_equal(full.instance, fast.instance)


@pytest.mark.parametrize("strategy", ["combined", "instanced"])
def test_same_inputs_same_bytes(strategy):
    """(h) deterministic, including rebuilt meshes and the noise background."""
    cam = small_camera()
    a, b = (
        render(
            random_scene(np.random.default_rng(5), 4, cam),
            cam,
            background=Background.noise(3),
            strategy=strategy,
        )
        for _ in range(2)
    )
    for name in ("rgb", "depth", "instance", "amodal", "ccm", "ccm_valid", "normals"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


@pytest.mark.parametrize("seed", range(6))
def test_strategies_agree(seed):
    """``combined`` and ``instanced`` casts pick the same surfaces (identical in practice; a
    ray through a shared edge may pick either triangle, so a few pixels may differ)."""
    cam = small_camera()
    rng = np.random.default_rng(200 + seed)
    objects = random_scene(rng, 5, cam)
    floor = PosedObject(ground_plane(size=30.0), level_camera_pose(1.0, pitch=0.2))
    env = [floor] if seed % 2 else []
    a = render(objects, cam, environment=env, strategy="combined")
    b = render(objects, cam, environment=env, strategy="instanced")
    assert (a.instance != b.instance).sum() <= 3
    assert (a.amodal != b.amodal).sum() <= 3
    same = (a.instance == b.instance) & (a.depth > 0)
    np.testing.assert_allclose(a.depth[same], b.depth[same], rtol=1e-6)
    np.testing.assert_allclose(a.ccm[:, same], b.ccm[:, same], atol=1e-6)
    with pytest.raises(ValueError, match="strategy"):
        render(objects, cam, strategy="fastest")


def test_instanced_reuses_the_embree_scene_of_each_mesh():
    cam = small_camera()
    objects = random_scene(np.random.default_rng(1), 2, cam)
    render_depth(objects, cam, strategy="instanced")
    built = [o.mesh.ray._scene for o in objects]
    moved = [PosedObject(o.mesh, Sim3(1.1, o.pose.rotation, o.pose.translation)) for o in objects]
    render_depth(moved, cam, strategy="instanced")
    assert all(o.mesh.ray._scene is s for o, s in zip(objects, built))


@pytest.mark.parametrize("strategy", ["combined", "instanced"])
def test_agrees_with_open3d_raycasting_scene(strategy):
    """(f) Open3D's Embree-backed RaycastingScene on the same float64 meshes gives the same
    depth (1e-4) and hit/miss/instance per pixel, except for a few edge pixels: both cast in
    float32 but trimesh shifts and rescales the vertices first, so rays grazing an edge or a
    silhouette can round to the other side (we allow 0.1% of the pixels; typically 0-3)."""
    o3d = pytest.importorskip("open3d")
    cam = PinholeCamera.from_fov(np.deg2rad(55.0), 160, 120)
    objects = random_scene(np.random.default_rng(11), 5, cam)
    ours = render_depth(objects, cam, strategy=strategy)

    scene = o3d.t.geometry.RaycastingScene()
    for obj in objects:
        v = obj.pose.apply(np.asarray(obj.mesh.vertices)).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(obj.mesh.faces.astype(np.uint32)))
    origins, dirs = camera_rays(cam)
    rays = o3d.core.Tensor(np.concatenate([origins, dirs], 1).astype(np.float32))
    out = scene.cast_rays(rays)
    t_hit = out["t_hit"].numpy().astype(np.float64)
    gid = out["geometry_ids"].numpy().astype(np.int64)
    hit = np.isfinite(t_hit)
    depth = np.where(hit, t_hit * -dirs[:, 2], 0.0).reshape(96 + 24, 160)
    instance = np.where(hit, gid, -1).reshape(depth.shape)

    differ = (instance != ours.instance) | ((depth > 0) != (ours.depth > 0))
    assert differ.sum() <= 0.001 * differ.size
    same = ~differ & (depth > 0)
    assert same.sum() > 0.1 * same.size
    assert np.abs(depth[same] - ours.depth[same]).max() <= 1e-4
