"""The Gaussian-splatting stage: rendering planar Gaussians, fitting them, and the stage in fusion."""

import numpy as np
import pytest

from siam.reconstruct import splat

K = np.array([100.0, 100.0, 19.5, 19.5])  # fx, fy, cx, cy of a 40 x 40 image
SETTINGS = splat.SplatSettings(iterations=60, surfels=5000, stride=1)


def view(depth=None, labels=None, motions=None, rgb=None) -> splat.SplatView:
    shape = (40, 40)
    return splat.SplatView(rgb=np.zeros(shape + (3,), np.uint8) if rgb is None else rgb,
                           depth=np.zeros(shape, np.float32) if depth is None else depth,
                           labels=np.full(shape, -1) if labels is None else labels, K=K, T_cam_world=np.eye(4),
                           motions={} if motions is None else motions)


def surfels(means, normals, sigma=0.01, opacity=0.9, colours=None, parts=None) -> splat.Surfels:
    means = np.asarray(means, float)
    n = len(means)
    return splat.Surfels(means=means, axes=splat.tangent_frames(np.asarray(normals, float)),
                         scales=np.full((n, 2), sigma), opacity=np.full(n, opacity),
                         colours=np.full((n, 3), 0.5) if colours is None else np.asarray(colours, float),
                         parts=np.zeros(n, int) if parts is None else np.asarray(parts))


def rendered(sf: splat.Surfels, v: splat.SplatView) -> dict:
    import torch

    with torch.no_grad():
        out = splat.render(splat._Params(sf), v, 1, reach=6)
    return {k: t.numpy().reshape(40, 40, *t.shape[1:]) for k, t in out.items()}


def test_a_surfel_facing_the_camera_renders_its_depth_colour_and_opacity_where_its_part_moved():
    sf = surfels([[0.005, 0.005, 1.0]], [[0.0, 0.0, -1.0]], colours=[[1.0, 0.0, 0.0]], parts=[1])  # on pixel (20, 20)
    out = rendered(sf, view())
    v, u = np.unravel_index(np.argmax(out["acc"]), (40, 40))
    assert (u, v) == (20, 20)
    assert out["acc"][v, u] == pytest.approx(0.9, abs=0.02)
    assert out["z"][v, u] / out["acc"][v, u] == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(out["rgb"][v, u] / out["acc"][v, u], [1.0, 0.0, 0.0], atol=0.03)  # colours live in 0.02..0.98
    assert out["normal"][v, u, 2] < 0  # towards the camera
    assert out["acc"][v, u + 6] < 0.02  # 6 px = 6 cm at 1 m: six standard deviations off
    # Part 1 moved 10 cm to +x at this view: it renders 10 px to the right.
    motion = np.eye(4)
    motion[0, 3] = 0.1
    moved = rendered(sf, view(motions={1: motion}))
    assert np.unravel_index(np.argmax(moved["acc"]), (40, 40)) == (20, 30)


def test_the_front_surfel_hides_the_one_behind_it_whatever_their_order():
    means, normals = [[0.0, 0.0, 1.5], [0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]] * 2
    for order in ([0, 1], [1, 0]):
        out = rendered(surfels(np.asarray(means)[order], np.asarray(normals)[order], sigma=0.03), view())
        acc, z = out["acc"][20, 20], out["z"][20, 20]
        # Front: alpha ~0.9; behind: 0.9 x the 0.1 left.
        assert acc == pytest.approx(0.9 + 0.1 * 0.9, abs=0.02)
        assert z / acc == pytest.approx((0.9 * 1.0 + 0.09 * 1.5) / 0.99, abs=0.01)


def test_fitting_pulls_noisy_surfels_onto_the_plane_every_frame_measured():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.2, 0.2, (1500, 2))
    truth = np.column_stack([xy, np.full(len(xy), 1.0)])
    start = truth + np.column_stack([np.zeros((len(xy), 2)), rng.normal(0, 0.006, len(xy))])
    sf = surfels(start, np.tile([0.0, 0.0, -1.0], (len(xy), 1)), sigma=0.008)
    plane = np.ones((40, 40), np.float32)  # a plane at 1 m fills the image
    views = [view(depth=plane, labels=np.zeros((40, 40), int), rgb=np.full((40, 40, 3), 128, np.uint8))]
    fitted, losses = splat.fit(sf, views, voxel=0.004, s=SETTINGS)
    before = np.median(np.abs(start[:, 2] - 1.0))
    after = np.median(np.abs(fitted.means[:, 2] - 1.0))
    assert after < 0.5 * before
    assert np.mean(losses[-5:]) < losses[0]
    depth, share = splat.refined_depth(fitted, views[0], SETTINGS)
    assert share > 0.9
    assert np.median(np.abs(depth - 1.0)) < 0.002


def test_baked_colours_come_from_the_parts_own_surfels_nearby():
    sf = surfels([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.01, 0.01, 0], [1, 1, 1]], [[0, 0, 1.0]] * 5,
                 colours=[[1, 0, 0]] * 4 + [[0, 0, 1]], parts=[0, 0, 0, 0, 1])
    colours, near = splat.baked_colours(sf, 0, np.array([[0.005, 0.005, 0.0], [0.5, 0.5, 0.5]]), reach=0.02)
    assert colours[0].tolist() == [255, 0, 0]
    assert near.tolist() == [True, False]
