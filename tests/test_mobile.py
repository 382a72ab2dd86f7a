"""The mobile base: placement geometry, driving around the object, real-size objects, the fixed arm."""

import json
import tempfile
from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from siam.capture import read_capture, read_ground_truth
from siam.objects import generate
from siam.objects.asset import write_urdf
from siam.pipeline import SimulateConfig, simulate
from siam.sim import placement
from siam.sim.interaction import (
    PROTOCOL_MAX_FRACTION,
    InteractionConfig,
    Recording,
    _Runner,
    _wait_until_still,
    look_at_camera,
    run_interaction,
)
from siam.sim.oracle import handle_grasp
from siam.sim.render import FrameRenderer
from siam.sim.robot import SHOULDER_Z, base_pose_facing, shoulder_position
from siam.sim.scene import build_scene
from siam.types import CameraIntrinsics

K_SMALL = CameraIntrinsics.realsense_like(160, 120)
SQUARE = np.array([[1.5, -0.5], [2.5, -0.5], [2.5, 0.5], [1.5, 0.5]])


def test_a_drive_past_the_object_goes_round_it():
    footprint = placement.Footprint(SQUARE)
    start, goal = np.array([0.5, 0.0, 0.0, 0.0]), np.array([3.5, 0.0, np.pi, 0.4])
    waypoints = placement.drive_waypoints(start, goal, footprint)
    assert len(waypoints) > 2 and np.allclose(waypoints[-1], goal)
    path = np.vstack([start, *waypoints])
    for a, b in zip(path[:-1], path[1:]):
        line = a[None, :2] + np.linspace(0, 1, 30)[:, None] * (b[:2] - a[:2])[None]
        assert np.all(footprint.clearance(line) > 0.3), (a, b)
    # A drive that clears the object is one straight segment.
    assert len(placement.drive_waypoints(start, np.array([0.8, 0.6, 1.0, 0.2]), footprint)) == 1


def test_a_grasp_base_faces_the_approach_and_the_lift_follows_the_height():
    point = np.array([2.0, 1.0, 1.2])
    approach = np.array([0.0, 1.0, 0.0])
    base = next(placement.grasp_bases(point, approach, -approach, np.zeros(2)))
    assert np.isclose(base[2], np.pi / 2)  # facing +y, where the approach goes
    shoulder = shoulder_position(base)
    assert 0.3 < point[1] - shoulder[1] < 0.7 and abs(shoulder[2] - point[2]) < 0.1
    low = base_pose_facing(np.array([0.0, 0.0, -5.0]), np.array([1.0, 0.0, 0.0]), 0.5, 0.0)
    assert low[3] == 0.0 and shoulder_position(low)[2] > SHOULDER_Z  # the lift stops at its travel


def test_portrait_view_rolls_the_camera_a_quarter_turn():
    eye, target = np.array([0.0, 0.0, 1.5]), np.array([2.0, 0.0, 1.0])
    T, P = look_at_camera(eye, target), look_at_camera(eye, target, portrait=True)
    np.testing.assert_allclose(T[:3, 2], P[:3, 2])
    assert np.isclose(np.linalg.det(P[:3, :3]), 1.0) and abs(P[:3, 0] @ [0, 0, 1]) > 0.9


def test_a_refrigerator_facing_away_is_reached_from_its_front(tmp_path):
    """A full-size refrigerator 2 m ahead with its doors facing away: the robot drives round it
    (never over it), looks at the doors, pulls one open and comes back to where it looked from."""
    asset = generate("refrigerator", 4)
    urdf = write_urdf(asset, Path(tempfile.mkdtemp(dir=tmp_path)))
    T = np.eye(4)
    T[:3, 3] = [2.2, 0.0, 0.0]  # object +x (its front) points away from the robot at the origin
    scene = build_scene(T, K_SMALL, urdf=urdf, object_name=asset.name)
    rng = np.random.default_rng(0)
    result, grasp = run_interaction(scene, lambda s, pre, rigid=(): handle_grasp(s, asset, pre, rng), InteractionConfig(), rng,
                                    Recording(views=0))
    assert result.moved, result.reason
    observe = [p for p in result.placements if p["phase"] == "observe" and "left" not in p]
    assert observe[-1]["base"]["x"] > 2.2 + 0.3  # it looked from the front, beyond the refrigerator
    front = [p for p in result.placements if p["phase"] == "attempt"]
    assert front and all(p["base"]["x"] > 2.5 for p in front)
    np.testing.assert_allclose(result.pre.T_world_cam, result.post.T_world_cam, atol=5e-3)
    (part,) = [p for p in scene.part_joint if scene.parts[p].name == grasp.part]
    moved = abs(result.states_after[part] - result.states_before[part])
    assert moved >= 0.05 * 1.5
    # The looks from the sides it left, before the pre frame: the untouched object, other poses.
    assert result.looks and all(f.t < 0 for f in result.looks) and result.look_states == [result.states_before] * len(result.looks)
    eyes = np.array([f.T_world_cam[:3, 3] for f in [result.pre, *result.looks]])
    assert min(np.linalg.norm(a - b) for i, a in enumerate(eyes) for b in eyes[i + 1:]) >= 0.05


def test_a_real_size_capture_records_where_the_base_stood(tmp_path):
    r = simulate(SimulateConfig(out=tmp_path / "cap", category="dishwasher", seed=2, views=1, width=160, height=120,
                                grasp="oracle"))
    assert r.moved and r.moved_fraction >= 0.05
    doc = json.loads((r.capture_dir / "capture.json").read_text())
    phases = [p["phase"] for p in doc["placements"]]
    assert phases[0] == "observe" and "attempt" in phases and phases[-1] == "post"
    assert set(doc["placements"][0]["base"]) == {"x", "y", "yaw", "lift"}
    assert read_capture(r.capture_dir).meta.placements == tuple(doc["placements"])
    assert "mobile base" in doc["robot"]["name"]


def test_the_fixed_arm_and_tabletop_size_keep_the_earlier_world(tmp_path):
    r = simulate(SimulateConfig(out=tmp_path / "cap", category="safe", seed=1, views=0, width=160, height=120,
                                size="tabletop", robot="fixed", grasp="oracle"))
    cap = read_capture(r.capture_dir)
    assert cap.meta.placements == () and "mobile" not in cap.meta.robot
    assert np.linalg.norm(cap.pre.T_world_cam[:2, 3]) < 0.9  # the arm stands at the origin


def test_the_robot_waits_until_a_swinging_part_is_still(tmp_path):
    asset = generate("safe", 0, size="tabletop")
    urdf = write_urdf(asset, tmp_path / "safe")
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = [0.7, 0.0, 0.0]
    scene = build_scene(T, K_SMALL, urdf=urdf)
    run = _Runner(scene, InteractionConfig())
    renderer = FrameRenderer(scene)
    try:
        eye = np.array([0.25, 0.0, 0.55])
        q = run.try_solve(_gl(look_at_camera(eye, np.array([0.7, 0.0, 0.2]))), camera=True)[0]
        scene.data.qpos[scene.arm.qpos] = q
        run.q_cmd = q
        (part,) = scene.part_joint
        scene.data.qvel[scene.model.jnt_dofadr[scene.part_joint[part]]] = 1.5  # the door swings on
        waited = _wait_until_still(run, renderer)
    finally:
        renderer.close()
    assert waited > 0.3
    assert abs(scene.data.qvel[scene.model.jnt_dofadr[scene.part_joint[part]]]) < 0.05


def _gl(T_cv: np.ndarray) -> np.ndarray:
    from siam.sim.render import opengl_to_opencv

    return opengl_to_opencv(T_cv)


def test_a_lid_and_a_drop_down_door_stay_in_view_as_they_open(tmp_path):
    """The viewpoint leaves room around the object: a box lid swinging up and a dishwasher door
    dropping down are still seen after the interaction (with the object's box filling 90% of the
    image they left it, and both were modelled as drawers)."""
    for category, seed in (("box", 1000004), ("dishwasher", 1000001)):
        r = simulate(SimulateConfig(out=tmp_path / category, category=category, seed=seed, views=0, width=160,
                                    height=120, grasp="oracle"))
        cap = read_capture(r.capture_dir, with_labels=True)
        part = read_ground_truth(r.capture_dir, load_meshes=False).moved_part
        assert r.moved and (cap.post.labels == part).sum() >= 0.5 * (cap.pre.labels == part).sum(), category


def test_a_heavy_door_pulled_open_is_still_open_in_the_post_frame(tmp_path):
    """The arm stops a full-size door it pulled open (at least 25% of its range); held until still
    before letting go, the door does not spring back off the gripper and swing shut before the
    post frame (this door did: 3% of its range observed; two of six doors, seeds 0-5). The oracle
    grasps its handle, so that what the interaction prior proposes does not decide what this tests
    (with the weights shipped on 2026-12-24, eleventh session, all three grasps hold the static
    wall and frame of this door)."""
    r = simulate(SimulateConfig(out=tmp_path / "cap", category="door", seed=1, views=0, grasp="oracle"))
    assert r.moved and r.moved_fraction >= 0.2


def test_with_no_side_likely_the_robot_acts_on_the_likeliest(tmp_path):
    """The proposer rates no point movable (>= 0.5) from any side: the robot does not give up but
    goes back to the side whose likeliest point was highest and acts there at any probability."""
    from siam.errors import NothingLikelyMovableError

    asset = generate("refrigerator", 4)
    urdf = write_urdf(asset, Path(tempfile.mkdtemp(dir=tmp_path)))
    T = np.eye(4)
    T[:3, 3] = [2.2, 0.0, 0.0]  # its doors face away (+x)
    scene = build_scene(T, K_SMALL, urdf=urdf, object_name=asset.name)
    rng = np.random.default_rng(0)
    asked = []

    def unsure(s, pre, rigid=(), min_movable=None):
        eye_x = float(pre.T_world_cam[0, 3])
        asked.append((eye_x, min_movable))
        if min_movable is None:  # likelier the farther round the front the camera is, never 0.5
            raise NothingLikelyMovableError("nothing likely movable", 0.2 + 0.05 * eye_x)
        return handle_grasp(s, asset, pre, rng)

    result, _ = run_interaction(scene, unsure, InteractionConfig(), rng, Recording(views=0))
    assert result.moved, result.reason
    relaxed = [x for x, m in asked if m == 0.0]
    assert len(relaxed) == 1 and relaxed[0] == max(x for x, _ in asked)
    why = [p for p in result.placements if "likeliest" in p.get("why", "")]
    assert len(why) == 1 and why[0]["base"]["x"] > 2.5


def _sides_looked_from(monkeypatch, here: float, fresh: dict[float, float], known: dict[float, float] | None = None):
    """Run the robot's choice of where to look after a rigid grasp (``_surer_side``) with the
    proposals each side would give (azimuth -> score): what it returns, the azimuths it looked
    from in order, and the sides left to look from later."""
    from types import SimpleNamespace

    from siam.sim import interaction

    def side_of(az):
        return (float(np.cos(np.radians(az))), float(np.sin(np.radians(az))), 0.0)

    looked = []

    def look(run, renderer, scene, box, side, footprint, ik_check, grasp_fn, rng, rec):
        az = float(np.round(np.degrees(np.arctan2(side[1], side[0]))))
        looked.append(az)
        return np.eye(4), np.zeros(6), None, SimpleNamespace(score=fresh[az])

    monkeypatch.setattr(interaction, "_look_from", look)
    T_cam = np.eye(4)
    T_cam[:3, 3] = [2.0, 0.0, 1.0]
    sides = [((known or {}).get(az, -1.0), az, side_of(az)) for az in fresh]
    view = SimpleNamespace(T_cam=T_cam, box=SimpleNamespace(center=np.zeros(3)), footprint=None,
                           sides=sorted(sides, key=lambda s: -s[0]))
    run = SimpleNamespace(ik=SimpleNamespace(base_q=np.zeros(4)))
    out = interaction._surer_side(run, None, None, lambda *a, **k: None, None, None, None, view, [], (),
                                  SimpleNamespace(score=here))
    return out, looked, {s[1]: s[0] for s in view.sides}


def test_after_a_rigid_grasp_an_unsure_view_sends_the_robot_round_the_object(monkeypatch):
    """What is left in view after a rigid grasp is unsure (0.42): the robot looks from the sides
    it has not seen, until one offers a sure candidate (0.7 at 90 degrees), and keeps the others'
    scores; with none sure, it looks from the surest side again (the next surest, should that
    fresh frame offer nothing); with a sure candidate left in view, it looks nowhere else, unless
    a side seen before scored higher."""
    fresh = {45.0: 0.5, -45.0: 0.45, 90.0: 0.7, -90.0: 0.9}
    out, looked, left = _sides_looked_from(monkeypatch, 0.42, fresh)
    assert out[3].score == 0.7 and looked == [45.0, -45.0, 90.0]
    assert left == {45.0: 0.5, -45.0: 0.45, -90.0: -1.0}
    out, looked, _ = _sides_looked_from(monkeypatch, 0.42, {45.0: 0.5, -45.0: 0.55, 90.0: 0.3})
    assert looked == [45.0, -45.0, 90.0] and [score for score, _ in out] == [0.55, 0.5, 0.42, 0.3]
    assert np.allclose(out[0][1], [np.cos(np.radians(-45)), np.sin(np.radians(-45)), 0])
    out, looked, _ = _sides_looked_from(monkeypatch, 0.42, {45.0: 0.3})
    assert np.allclose(out[0][1], [1.0, 0.0, 0.0])  # back to this view's own side
    out, looked, _ = _sides_looked_from(monkeypatch, 0.65, fresh)
    assert out is None and looked == []
    out, looked, _ = _sides_looked_from(monkeypatch, 0.65, fresh, known={-90.0: 0.8})
    assert out[3].score == 0.9 and looked == [-90.0]


def test_with_every_candidate_here_found_rigid_the_robot_acts_on_the_likeliest_other_side(monkeypatch):
    """Two grasps found the faces in this view rigid, and the sides looked from after them showed
    nothing likely movable (their likeliest neighbourhoods 0.36, 0.50, 0.48): the robot looks from
    this view's side again for a less likely candidate, and, with every one there on a rigid face,
    from the other sides, the likeliest first, and acts from the first that offers one."""
    from types import SimpleNamespace

    from siam.sim import interaction

    def side_of(az):
        return np.array([np.cos(np.radians(az)), np.sin(np.radians(az)), 0.0])

    looked = []

    def look(run, renderer, scene, box, side, footprint, ik_check, grasp_fn, rng, rec, offers=(-135.0,)):
        az = float(np.round(np.degrees(np.arctan2(side[1], side[0]))))
        looked.append(az)
        if az in offers:
            return np.eye(4), np.zeros(6), az, SimpleNamespace(score=0.02)
        return "learned proposer: every candidate in view lies on a face already found rigid"

    monkeypatch.setattr(interaction, "_look_from", look)
    monkeypatch.setattr(interaction, "_take_view", lambda run, scene, view, seen: None)
    T_cam = np.eye(4)
    T_cam[:3, 3] = [2.0, 0.0, 1.0]  # this view's side: +x
    view = SimpleNamespace(T_cam=T_cam, box=SimpleNamespace(center=np.zeros(3)), footprint=None, sides=[],
                           unlikely=[(0.36, side_of(45.0)), (0.50, side_of(180.0)), (0.48, side_of(-135.0))])
    run = SimpleNamespace(ik=SimpleNamespace(base_q=np.zeros(4)))
    attempts = [{}]
    grasp, action = interaction._less_likely_here(run, None, None, lambda *a, **k: None, None, None, None, view, [],
                                                  (), attempts, "")
    assert looked == [0.0, 180.0, -135.0] and grasp.score == 0.02 and action.startswith("next candidate, less likely")
    looked.clear()
    monkeypatch.setattr(interaction, "_look_from", partial(look, offers=()))
    grasp, action = interaction._less_likely_here(run, None, None, lambda *a, **k: None, None, None, None, view, [],
                                                  (), attempts, "")
    assert grasp is None and looked == [0.0, 180.0, -135.0, 45.0] and "none less likely" in attempts[-1]["then"]


def test_a_grasp_seen_from_another_side_is_acted_on_from_the_side_it_faces(monkeypatch):
    """The side looked from after a rigid grasp offers a candidate on a face turned 90 degrees
    from it (a door seen edge-on gives the model a few dozen points): the robot looks again from
    the side that candidate faces, and acts from there."""
    from types import SimpleNamespace

    from siam.sim import interaction

    looked = []

    def look(run, renderer, scene, box, side, footprint, ik_check, grasp_fn, rng, rec):
        looked.append(np.round(side, 3).tolist())
        return np.eye(4), np.zeros(6), "facing", SimpleNamespace(score=0.7, approach=np.array([0.0, -1.0, 0.0]))

    monkeypatch.setattr(interaction, "_look_from", look)
    T_cam = np.eye(4)
    T_cam[:3, 3] = [2.0, 0.0, 1.0]  # the view from +x
    seen = (T_cam, np.zeros(6), "edge-on", SimpleNamespace(score=0.7, approach=np.array([0.0, -1.0, 0.0])))
    view = SimpleNamespace(box=SimpleNamespace(center=np.zeros(3)), footprint=None)
    run = SimpleNamespace(ik=SimpleNamespace(base_q=np.zeros(4)))
    out = interaction._facing(run, None, None, lambda *a, **k: None, None, None, None, view, [], (), seen)
    assert out[2] == "facing" and looked == [[0.0, 1.0, 0.0]]
    seen = (T_cam, np.zeros(6), "head-on", SimpleNamespace(score=0.7, approach=np.array([-1.0, 0.0, 0.0])))
    assert interaction._facing(run, None, None, lambda *a, **k: None, None, None, None, view, [], (), seen)[2] == "head-on"


def test_no_side_sure_the_robot_goes_back_to_the_surest_then_the_next(monkeypatch):
    """No side offered a sure proposal: the robot looks again from the surest side (0.55); when
    that fresh frame no longer offers a grasp, from the next surest (0.5), and acts from there. A
    side that fails on its second look is recorded with why, and none left is None, each reason
    kept (the error then names them, not an unreachable viewpoint)."""
    from types import SimpleNamespace

    from siam.sim import interaction

    def side_of(az):
        return np.array([np.cos(np.radians(az)), np.sin(np.radians(az)), 0.0])

    looked = []

    def look(side, offers=(-45.0,)):
        az = float(np.round(np.degrees(np.arctan2(side[1], side[0]))))
        looked.append(az)
        if az in offers:
            return np.eye(4), np.zeros(6), az, SimpleNamespace(score=0.5, approach=-side)
        return "no candidate grasp facing the camera has a free approach"

    box = SimpleNamespace(center=np.zeros(3))
    monkeypatch.setattr(interaction.placement, "side_toward", lambda center, start, az: side_of(az))
    run = SimpleNamespace(ik=SimpleNamespace(base_q=np.zeros(4)))
    placements, left, sides = [], [], []
    unsure = [(0.5, -45.0), (0.55, 45.0), (0.3, 90.0)]
    out = interaction._back_to_unsure(look, run, placements, left, unsure, box, np.zeros(2), sides)
    assert out[2] == -45.0 and looked == [45.0, -45.0]
    assert [p.get("why") for p in placements] == ["the surest proposal of all sides", "the next surest proposal (2 of 3)"]
    assert "left" in placements[0] and left == ["side +45 deg, looked at again: no candidate grasp facing the camera "
                                                "has a free approach"]
    looked.clear()
    left.clear()
    assert interaction._back_to_unsure(partial(look, offers=()), run, [], left, unsure, box, np.zeros(2), sides) is None
    assert looked == [45.0, -45.0, 90.0] and len(left) == 3


def _observe_with(monkeypatch, offers: dict[float, tuple[float, str]]):
    """``_observe_mobile`` with each side's look replaced by ``offers``: azimuth -> (score, what)
    of the grasp proposed from there, what one of ``top`` (lift off the top), ``front`` (pull out
    of the face turned to that side) or ``flap`` (lift, grasped on that face); a side not in it
    offers none. Returns the grasp acted on and the azimuths looked from, in order."""
    from types import SimpleNamespace

    import mujoco

    from siam.sim import interaction

    def side_of(center, start, az):
        return np.array([np.cos(np.radians(az)), np.sin(np.radians(az)), 0.0])

    looked, up = [], np.array([0.0, 0.0, 1.0])

    def look(run, renderer, scene, box, side, **kw):
        az = float(np.round(np.degrees(np.arctan2(side[1], side[0]))))
        looked.append(az)
        if az not in offers:
            return "no candidate grasp facing the camera has a free approach"
        score, what = offers[az]
        approach, pull = {"top": (-up, up), "front": (-side, side), "flap": (-side, up)}[what]
        T = np.eye(4)
        T[:3, 3] = 2.0 * side
        return T, np.zeros(6), az, SimpleNamespace(score=score, approach=approach, pull=pull)

    monkeypatch.setattr(interaction.placement, "side_toward", side_of)
    monkeypatch.setattr(interaction, "_look_from", look)
    arm = "".join('<body><joint type="hinge"/><geom size="0.01" mass="0.1"/>' for _ in range(6)) + "</body>" * 6
    model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{arm}</worldbody></mujoco>")
    scene = SimpleNamespace(model=model, data=mujoco.MjData(model), arm=SimpleNamespace(qpos=np.arange(6)),
                            object_name="cabinet")
    run = SimpleNamespace(q_cmd=None, base_cmd=np.zeros(4), ik=SimpleNamespace(base_q=np.zeros(4)))
    box = SimpleNamespace(center=np.zeros(3))
    seen = interaction._observe_mobile(run, None, scene, None, None, None, None, None, box, [], [], survey=False)
    return seen[3], looked


def test_a_lift_off_a_top_is_acted_on_only_when_no_side_offers_a_surer_grasp(monkeypatch):
    """Seen from where the robot starts, a cabinet whose fronts face away offers a lift off its
    top (0.65, sure enough on its own); the robot looks on and pulls the front seen from behind
    it (0.75). With no side surer than the top (a box's lid: pulls at 0.62 and 0.64 elsewhere,
    each sure enough on its own but less sure than the top), it looks from every side, goes back
    and lifts the top. A lift grasped on a front (a flap) is acted on at once, as is a certain
    lift off a top (the oracle's)."""
    grasp, looked = _observe_with(monkeypatch, {0.0: (0.65, "top"), 180.0: (0.75, "front")})
    assert grasp.score == 0.75 and looked == [0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0]
    grasp, looked = _observe_with(monkeypatch, {0.0: (0.65, "top"), 90.0: (0.62, "front"), 180.0: (0.64, "front")})
    assert grasp.score == 0.65 and grasp.approach[2] == -1.0 and looked[-1] == 0.0 and len(looked) == 9
    assert _observe_with(monkeypatch, {0.0: (0.65, "flap"), 180.0: (0.75, "front")})[1] == [0.0]
    assert _observe_with(monkeypatch, {0.0: (1.0, "top"), 180.0: (0.75, "front")})[1] == [0.0]


def test_with_the_survey_the_robot_looks_from_every_side_and_acts_from_the_surest(tmp_path):
    """Every side offers a sure grasp (score 0.6 or more), surer the nearer the camera stands to
    the refrigerator's front (+x). Without the survey the robot acts from the first side that
    offers one; with it, it looks from every side, takes the surest view again and acts from
    there; either way the door opens."""
    from dataclasses import replace

    asset = generate("refrigerator", 4)
    urdf = write_urdf(asset, Path(tempfile.mkdtemp(dir=tmp_path)))
    T = np.eye(4)
    T[:3, 3] = [2.2, 0.0, 0.0]  # its doors face away (+x)
    runs = {}
    for survey in (False, True):
        scene = build_scene(T, K_SMALL, urdf=urdf, object_name=asset.name)
        rng = np.random.default_rng(0)

        def surer_in_front(s, pre, rigid=(), min_movable=None):
            grasp = handle_grasp(s, asset, pre, rng)
            return replace(grasp, score=0.6 + 0.3 * float(np.clip(pre.T_world_cam[0, 3] / 5.0, 0.0, 1.0)))

        result, _ = run_interaction(scene, surer_in_front, InteractionConfig(survey=survey), rng, Recording(views=0))
        assert result.moved, result.reason
        runs[survey] = [p for p in result.placements if p["phase"] == "observe"]
    first, looked = runs[False], runs[True]
    assert not any(p.get("why") == "the surest proposal of all sides" for p in first)
    assert len([p for p in first if "score" in p and "why" not in p]) == 1  # it acted from the first side offering a grasp
    offered = [p for p in looked if "score" in p and "why" not in p]
    surest = [p for p in looked if p.get("why") == "the surest proposal of all sides"]
    assert len(offered) >= 4 and len(surest) == 1 and surest[0] is looked[-1]
    assert surest[0]["eye"][0] > max(p["eye"][0] for p in offered) - 0.05  # back at the side nearest the front


def test_a_door_grasped_beside_its_hinge_stops_with_the_hand_at_the_cap(tmp_path):
    """Held 12 mm from its hinge, a full-size door turns fast for the speed of the held point and,
    when the pull stopped at the protocol's cap, swung on about the grasp's ball joint (to 84% of
    its range here, 53% on the external split's `partnet_door_3` with the survey). Holding still,
    the robot's grip is rigid, as closed fingers are: the door stops with the hand, within the cap."""
    from dataclasses import replace

    asset = generate("door", 1)
    urdf = write_urdf(asset, Path(tempfile.mkdtemp(dir=tmp_path)))
    T = np.diag([-1.0, -1.0, 1.0, 1.0])  # it faces the robot (-x)
    T[:3, 3] = [2.2, 0.0, 0.0]
    scene = build_scene(T, K_SMALL, urdf=urdf, object_name=asset.name)
    rng = np.random.default_rng(0)

    def beside_the_hinge(s, pre, rigid=(), min_movable=None):
        g = handle_grasp(s, asset, pre, rng)
        part = next(p for p in s.part_joint if s.parts[p].name == g.part)
        j = s.part_joint[part]
        axis, anchor = s.data.xaxis[j], s.data.xanchor[j]
        points = trimesh.sample.sample_surface(s.part_meshes()[part], 20000, seed=0)[0]
        face = np.percentile(points[:, 0], 5)  # the panel's face towards the robot (the handle stands out of it)
        front = points[np.abs(points[:, 0] - face) < 0.002]
        radial = front - anchor - np.outer((front - anchor) @ axis, axis)
        near = front[np.argmin(np.abs(np.linalg.norm(radial, axis=1) - 0.012))]  # 12 mm from the axis
        return replace(g, point=near, approach=np.array([1.0, 0.0, 0.0]))

    cfg = InteractionConfig(target_fraction=(0.3, 0.3))
    result, _ = run_interaction(scene, beside_the_hinge, cfg, rng, Recording(views=0))
    part = result.grasped_part
    j = scene.part_joint[part]
    span = float(np.diff(scene.model.jnt_range[j])[0])
    moved = abs(result.states_after[part] - result.states_before[part]) / span
    assert result.moved and 0.3 <= moved <= PROTOCOL_MAX_FRACTION, moved  # without the rigid grip: 0.84
