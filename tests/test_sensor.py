"""The realistic depth sensor, the camera-pose error, and what modeling does against them:
flying-pixel filtering and the alignment of the post frame onto the pre frame."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from siam.camera import backproject, supported_pixels
from siam.errors import ConfigError
from siam.registration import align_static
from siam.sim.sensor import (
    PoseError,
    PoseErrorConfig,
    RealisticDepthConfig,
    RealisticSensor,
    realistic_depth,
    shift_image,
)
from siam.types import CameraIntrinsics, RGBDFrame

K = CameraIntrinsics.realsense_like(640, 480)  # the sensor model's noise depends on the focal length in pixels
GREY = np.full((480, 640, 3), 128, np.uint8)
QUIET = RealisticDepthConfig(n_holes_max=0, flying_share=0.0, edge_dropout=0.0)


def _wall_and_box(z_wall=2.0, z_box=1.0) -> np.ndarray:
    depth = np.full((480, 640), z_wall, np.float32)
    depth[160:320, 240:400] = z_box
    return depth


def test_realistic_depth_is_seeded_and_its_error_grows_with_depth_squared_in_disparity_steps():
    plane_near = np.full((480, 640), 0.8, np.float32)
    plane_far = np.full((480, 640), 2.4, np.float32)
    a = realistic_depth(plane_far, GREY, K, np.random.default_rng(3), QUIET)
    b = realistic_depth(plane_far, GREY, K, np.random.default_rng(3), QUIET)
    np.testing.assert_array_equal(a, b)
    near = realistic_depth(plane_near, GREY, K, np.random.default_rng(4), QUIET)
    err_near, err_far = (near - 0.8)[near > 0].std(), (a - 2.4)[a > 0].std()
    assert 6.0 < err_far / err_near < 12.0  # (2.4 / 0.8)^2 = 9
    fb = K.fx * QUIET.baseline_m
    disparity = fb / a[a > 0]
    steps = disparity / QUIET.subpixel_px
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)


def test_the_right_imager_leaves_a_shadow_left_of_a_nearer_surface_only():
    depth = _wall_and_box(z_box=0.5)
    out = realistic_depth(depth, GREY, K, np.random.default_rng(0), QUIET)
    row = out[240]
    # Disparity jump: fx * b * (1/0.5 - 1/2) = 383 * 0.05 * 1.5 = 28.7 px, less half a pixel of margin.
    assert np.all(row[212:240] == 0) and np.all(row[150:210] > 0)
    assert np.all(row[400:440] > 0)  # right of the box the wall is seen
    assert np.all(row[242:398] > 0)


def test_depth_edges_fly_or_drop_and_the_filter_removes_the_flyers():
    depth = _wall_and_box()
    cfg = RealisticDepthConfig(n_holes_max=0, flying_share=1.0)
    out = realistic_depth(depth, GREY, K, np.random.default_rng(1), cfg)
    right_edge = out[180:300, 399:401]
    between = (right_edge > 1.05) & (right_edge < 1.95)
    assert between.mean() > 0.3  # flying pixels between box and wall
    kept = supported_pixels(out, 0.02)
    e = out[180:300, 399:401]
    flyers = (np.abs(e - 1.0) > 0.04) & (np.abs(e - 2.0) > 0.08) & (e > 0)
    assert flyers.sum() > 50 and (kept[180:300, 399:401] & flyers).sum() <= 0.1 * flyers.sum()
    assert kept[200:280, 260:380].mean() > 0.99 and kept[20:120, 20:200].mean() > 0.99  # surfaces stay


def test_dark_saturated_and_grazing_surfaces_give_no_depth():
    depth = np.full((480, 640), 1.0, np.float32)
    rgb = GREY.copy()
    rgb[:, :160] = 0  # black
    rgb[200:280, 300:340] = 255  # saturated, facing the camera (within 12 deg of the rays): a specular highlight
    out = realistic_depth(depth, rgb, K, np.random.default_rng(2), QUIET)
    assert (out[:, :160] == 0).mean() > 0.8 and np.all(out[200:280, 300:340] == 0) and np.all(out[5:-5, 400:600] > 0)
    v, u = np.mgrid[0:480, 0:640]
    oblique = (1.0 + 0.002 * (u - K.cx)).astype(np.float32)  # about 27 degrees: a white panel is read
    white = np.full((480, 640, 3), 255, np.uint8)
    assert (realistic_depth(oblique, white, K, np.random.default_rng(2), QUIET)[5:-5, 5:-5] > 0).mean() > 0.99
    # A surface almost along the view rays: 2 cm deeper per pixel, 2% of the depth and under the
    # edge step, so not an edge; more than 80 degrees from the rays where its depth is under 1.35 m.
    grazing = (1.0 + 0.02 * (u - K.cx)).astype(np.float32)
    grazing[(grazing <= 0.3) | (grazing > 2.9)] = 0
    assert np.all((grazing[:, 322:334] > 1.0) & (grazing[:, 322:334] < 1.3))
    assert (realistic_depth(grazing, GREY, K, np.random.default_rng(2), QUIET)[:, 322:334] == 0).mean() > 0.9
    inclined = (1.0 + 0.002 * (u - K.cx)).astype(np.float32)  # about 27 degrees: seen
    assert (realistic_depth(inclined, GREY, K, np.random.default_rng(2), QUIET)[5:-5, 5:-5] > 0).mean() > 0.99


def test_colour_is_off_depth_by_the_drawn_offset_and_labels_stay_with_depth():
    sensor = RealisticSensor.draw(RealisticDepthConfig(misregistration_px=1.0), np.random.default_rng(5))
    assert all(abs(o) <= 1.0 for o in sensor.offset_px)
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[:, 320:] = 200
    shifted = shift_image(rgb, (1.0, 0.0))
    assert shifted[0, 320, 0] == 0 and shifted[0, 321, 0] == 200
    depth, out_rgb = sensor.apply(_wall_and_box(), rgb, K, np.random.default_rng(0))
    assert out_rgb.shape == rgb.shape and depth.shape == (480, 640)
    with pytest.raises(ConfigError, match="min-depth-m"):
        RealisticDepthConfig(min_depth_m=4.0)


def test_pose_error_has_its_size_and_the_hand_eye_part_is_constant():
    cfg = PoseErrorConfig(hand_eye_mm=3.0, hand_eye_deg=0.3, repeat_mm=1.0, repeat_deg=0.1)
    errors = [PoseError.draw(cfg, np.random.default_rng(s)).hand_eye for s in range(400)]
    rms_mm = np.sqrt(np.mean([np.sum(E[:3, 3] ** 2) for E in errors])) * 1000
    rms_deg = np.sqrt(np.mean([Rotation.from_matrix(E[:3, :3]).magnitude() ** 2 for E in errors])) * 180 / np.pi
    assert 2.6 < rms_mm < 3.4 and 0.26 < rms_deg < 0.34
    pe = PoseError.draw(cfg, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    T = np.eye(4)
    a, b = pe.reported(T, rng), pe.reported(T, rng)
    assert 0 < np.linalg.norm(a[:3, 3] - b[:3, 3]) < 0.01
    np.testing.assert_allclose(np.linalg.inv(pe.hand_eye) @ pe.hand_eye, np.eye(4), atol=1e-12)


def _scene_points(rng) -> np.ndarray:
    """A floor, a wall and a box, sampled."""
    floor = np.c_[rng.uniform(0.5, 2.5, 6000), rng.uniform(-1, 1, 6000), np.zeros(6000)]
    wall = np.c_[np.full(4000, 2.5), rng.uniform(-1, 1, 4000), rng.uniform(0, 1.5, 4000)]
    box = np.c_[np.full(3000, 1.5), rng.uniform(-0.3, 0.3, 3000), rng.uniform(0, 0.8, 3000)]
    side = np.c_[rng.uniform(1.5, 2.0, 1500), np.full(1500, 0.3), rng.uniform(0, 0.8, 1500)]
    return np.vstack([floor, wall, box, side])


def test_align_static_recovers_a_small_pose_error_despite_a_moved_part():
    rng = np.random.default_rng(0)
    pts = _scene_points(rng)
    door = np.c_[np.full(2500, 1.45), rng.uniform(-0.3, 0.3, 2500), rng.uniform(0, 0.8, 2500)]
    swung = door + [-0.15, 0.1, 0.0]  # the door moved by far more than the gate
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, 0.002, 0.003]).as_matrix()
    T[:3, 3] = [0.004, -0.003, 0.002]
    src = (np.vstack([pts, swung]) - T[:3, 3]) @ T[:3, :3]  # inverse of T applied
    src += rng.normal(0, 0.001, src.shape)
    est, share, conditioning = align_static(src, np.vstack([pts, door]))
    np.testing.assert_allclose(est[:3, :3], T[:3, :3], atol=2e-4)
    np.testing.assert_allclose(est[:3, 3], T[:3, 3], atol=1.5e-3)
    assert share > 0.6 and conditioning > 0.02
    floor = pts[pts[:, 2] == 0]
    assert align_static(floor + [0.003, 0, 0], floor)[2] < 1e-3  # a floor alone can slide


def test_backproject_with_the_filter_drops_isolated_readings():
    depth = np.full((480, 640), 1.0, np.float32)
    depth[10, 10] = 1.5  # a speckle
    frame = RGBDFrame(rgb=GREY, depth=depth, T_world_cam=np.eye(4), K=K, t=0.0)
    all_pts, _ = backproject(frame)
    kept, pix = backproject(frame, 0.02)
    assert len(all_pts) == 480 * 640 and 10 * 640 + 10 not in set(pix.tolist())
    assert len(kept) > 480 * 640 - 10


def test_simulate_with_the_realistic_sensor_and_pose_error_records_them_and_models(tmp_path):
    import json

    from siam.cli import main
    from siam.pipeline import SimulateConfig, simulate

    out = tmp_path / "capture"
    simulate(SimulateConfig(out=out, category="storage", seed=3, part="drawer_1_0", grasp="oracle", views=2, width=320,
                            height=240, storage_layout=[["door"], ["drawer"]], size="tabletop", noise="realistic",
                            pose_error=True))
    truth = json.loads((out / "gt" / "sensor.json").read_text())
    assert truth["depth"]["model"] == "realistic" and 0 < truth["pose_error"]["hand_eye_translation_mm"] < 15
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["noise"] == "realistic" and config["config"]["pose_error"] is True
    model_dir = tmp_path / "model"
    assert main(["model", str(out), "--out", str(model_dir), "--no-shape", "--no-figures", "--accept-inconsistent"]) == 0
    doc = json.loads((model_dir / "model.json").read_text())
    aligned = [c for c in doc["consistency"]["checks"] if c["check"] == "post alignment"]
    assert len(aligned) == 1 and aligned[0]["value"] < 20
    # The measured noise widens the scene flow's evidence tolerance by one sigma of it; noise above
    # the reference also widens the vote on undecided points.
    noise = next(c for c in doc["consistency"]["checks"] if c["check"] == "depth noise")
    flow_cfg = json.loads((model_dir / "stages" / "perception.json").read_text())["config"]["flow"]
    assert flow_cfg["static_threshold_z2"] == pytest.approx(noise["value"] / 1000)
    assert "scene-flow evidence tolerance 8 mm + " in noise["detail"]
    above = noise["value"] > noise["tolerance"]
    assert (flow_cfg["tie_spacings"] == 3) == above and ("3 point spacings" in noise["detail"]) == above


def test_a_sensor_model_with_exact_depth_is_refused(tmp_path, capsys):
    from siam.cli import main

    assert main(["simulate", "--category", "box", "--noise", "realistic", "--no-depth-noise",
                 "--out", str(tmp_path / "c")]) == 2
    assert "--no-depth-noise" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_floor_heights_follow_the_floor_the_frame_shows_not_a_tilted_world():
    from siam.camera import floor_heights

    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(0.5, 3.0, 8000), rng.uniform(-1.5, 1.5, 8000), np.zeros(8000)]
    box = np.c_[rng.uniform(1.4, 1.8, 3000), rng.uniform(-0.3, 0.3, 3000), rng.uniform(0.0, 0.8, 3000)]
    pts = np.vstack([floor, box])
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, np.radians(0.4), 0.0]).as_matrix()  # a hand-eye error tilts the world
    T[:3, 3] = [0.0, 0.0, 0.004]
    seen = pts @ T[:3, :3].T + T[:3, 3]
    assert np.abs(seen[:8000, 2]).max() > 0.015  # in world z, the far floor reads 2 cm high
    h = floor_heights(seen, 0.0)
    assert np.abs(h[:8000]).max() < 0.002 and np.abs(h[8000:] - box[:, 2]).max() < 0.002
    steep = pts @ Rotation.from_rotvec([0.0, np.radians(5.0), 0.0]).as_matrix().T
    np.testing.assert_array_equal(floor_heights(steep, 0.0), steep[:, 2])  # no floor within 2 degrees: world z
