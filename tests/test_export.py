"""URDF export of an analytic cabinet (carcass, drawer, door) and its simulation check."""

import importlib
import json
import shutil

import numpy as np
import pytest
import trimesh
import yourdfpy
from lxml import etree

from siam.errors import ExportError, InvalidInputError, ObjectFormatError, UnknownNameError
from siam.export import (
    ExportConfig,
    ExportPart,
    ReplaySpec,
    VerifyConfig,
    export_urdf,
    read_replay,
    verify,
    write_replay,
)
from siam.export.urdf import joint_limits
from siam.export.verify import CheckRow, VerifyReport, _check_gravity, _check_sweep, _Joint, _Model
from siam.geometry import apply, joint_transform, rotation_about
from siam.types import CameraIntrinsics, JointEstimate, JointType, SolverStatus

DENSITY = 400.0
DRAWER_DELTA = 0.05  # m
DOOR_DELTA = 0.3  # rad
HINGE_OBJ = np.array([0.27, -0.39, 0.0])  # door hinge, object frame: the door's front left edge


def _pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


T_WORLD_OBJ = _pose(rotation_about([0.2, -0.1, 1.0], 0.6), [0.8, 0.3, 0.55])


def _cabinet_obj():
    """Object frame: a 0.5 x 0.8 x 1.0 m carcass open at +x in its upper half (2 cm walls),
    a drawer in that cavity with 1 cm clearance, and a door slab over the closed lower half."""
    outer = trimesh.creation.box([0.5, 0.8, 1.0])
    cavity = trimesh.creation.box(bounds=[[-0.229, -0.38, 0.01], [0.26, 0.38, 0.48]])
    carcass = outer.difference(cavity)
    drawer = trimesh.creation.box(bounds=[[-0.22, -0.37, 0.02], [0.25, 0.37, 0.47]])
    door = trimesh.creation.box(bounds=[[0.25, -0.39, -0.485], [0.27, 0.39, -0.015]])
    return carcass, drawer, door


def _world(mesh):
    return mesh.copy().apply_transform(T_WORLD_OBJ)


@pytest.fixture(scope="module")
def cabinet():
    carcass, drawer, door = _cabinet_obj()
    R = T_WORLD_OBJ[:3, :3]
    parts = [
        ExportPart("drawer", _world(drawer), JointEstimate(JointType.PRISMATIC, R @ [1.0, 0, 0], None, DRAWER_DELTA,
                                                           0.0, SolverStatus.CONVERGED)),
        # Axis -z: the door swings outwards (+x) about its hinge for a positive angle.
        ExportPart("door", _world(door), JointEstimate(JointType.REVOLUTE, R @ [0, 0, -1.0],
                                                       apply(T_WORLD_OBJ, HINGE_OBJ[None])[0], DOOR_DELTA, 0.0,
                                                       SolverStatus.CONVERGED)),
    ]
    return _world(carcass), parts


@pytest.fixture(scope="module")
def exported(cabinet, tmp_path_factory):
    base, parts = cabinet
    folder = tmp_path_factory.mktemp("export") / "model"
    folder.mkdir()
    result = export_urdf(base, parts, folder, T_world_base=T_WORLD_OBJ, cfg=ExportConfig(density_kg_m3=DENSITY))
    return folder, result


@pytest.fixture
def model_copy(exported, tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(exported[0], folder)
    return folder


def _snapshot(folder):
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


# --- export ---------------------------------------------------------------------------------


def test_export_writes_files_that_reload_and_stay_inside(exported):
    folder, result = exported
    assert result.urdf == folder / "object.urdf" and result.urdf.is_file()
    assert set(result.masses_kg) == {"base", "drawer", "door"}
    # The fixture's object pose is tilted on purpose (frames are checked below), and the export says so.
    assert result.hull_fallback == [] and len(result.notes) == 1
    assert result.notes[0].startswith("T_world_base: the base z axis is tilted 7.4 deg")
    for link, n in result.n_collision_pieces.items():
        assert (folder / "meshes" / f"{link}.obj").is_file()
        pieces = sorted((folder / "meshes").glob(f"{link}_collision_*.obj"))
        assert len(pieces) == n >= 1
        for path in pieces:
            piece = trimesh.load(path, force="mesh")
            assert len(piece.vertices) >= 4 and piece.volume > 1e-8 and piece.is_convex
    assert result.n_collision_pieces["base"] > 5, "the carcass is concave: one hull would fill its cavity"
    assert result.decomposition_s["base"] < 30
    urdf = yourdfpy.URDF.load(str(result.urdf), build_scene_graph=False, load_meshes=False)
    assert urdf.validate()
    filenames = [m.get("filename") for m in etree.parse(str(result.urdf)).getroot().iter("mesh")]
    assert len(filenames) == 3 + sum(result.n_collision_pieces.values())
    for fname in filenames:
        assert not fname.startswith("/") and ".." not in fname and fname.startswith("meshes/")
        assert (folder / fname).resolve().is_relative_to(folder.resolve())


def test_joint_frames_are_the_inputs_in_the_base_frame(exported, cabinet):
    folder, _ = exported
    _, drawer_obj, door_obj = _cabinet_obj()
    robot = yourdfpy.URDF.load(str(folder / "object.urdf"), build_scene_graph=False, load_meshes=False).robot
    joints = {j.name: j for j in robot.joints}
    assert set(joints) == {"joint_drawer", "joint_door"}
    door, drawer = joints["joint_door"], joints["joint_drawer"]
    # T_world_base is the object pose, so base-frame values are the analytic object-frame ones.
    assert door.type == "revolute" and door.parent == "base" and door.child == "door"
    np.testing.assert_allclose(door.origin, _pose(np.eye(3), HINGE_OBJ), atol=1e-9)
    np.testing.assert_allclose(door.axis, [0, 0, -1], atol=1e-9)
    assert drawer.type == "prismatic"
    np.testing.assert_allclose(drawer.origin, _pose(np.eye(3), drawer_obj.centroid), atol=1e-9)
    np.testing.assert_allclose(drawer.axis, [1, 0, 0], atol=1e-9)
    # At joint 0 each visual mesh, posed by T_world_base and its joint frame, is the input mesh.
    _, parts = cabinet
    for part in parts:
        local = trimesh.load(folder / "meshes" / f"{part.name}.obj", force="mesh", process=False)
        posed = apply(T_WORLD_OBJ @ joints[f"joint_{part.name}"].origin, local.vertices)
        np.testing.assert_allclose(posed, part.mesh.vertices, atol=1e-7)


def test_forward_kinematics_at_the_observed_state_moves_parts_like_the_estimate(exported, cabinet):
    folder, _ = exported
    _, parts = cabinet
    urdf = yourdfpy.URDF.load(str(folder / "object.urdf"), load_meshes=False)
    urdf.update_cfg({"joint_drawer": DRAWER_DELTA, "joint_door": DOOR_DELTA})
    for part in parts:
        T_base_link = urdf.get_transform(frame_to=part.name, frame_from="base")
        local = trimesh.load(folder / "meshes" / f"{part.name}.obj", force="mesh", process=False)
        j = part.joint
        expected = apply(joint_transform(j.type, j.axis, j.origin, j.delta), part.mesh.vertices)
        np.testing.assert_allclose(apply(T_WORLD_OBJ @ T_base_link, local.vertices), expected, atol=1e-7)


def test_limits_cover_the_observed_motion_with_the_priors(exported):
    folder, _ = exported
    robot = yourdfpy.URDF.load(str(folder / "object.urdf"), build_scene_graph=False, load_meshes=False).robot
    limits = {j.name: (j.limit.lower, j.limit.upper) for j in robot.joints}
    assert limits["joint_door"] == pytest.approx((0.0, np.pi / 2))  # 0.3 / 0.4 < pi/2: the prior wins
    assert limits["joint_drawer"] == pytest.approx((0.0, DRAWER_DELTA / 0.4))  # under 0.9 x 0.47 m


@pytest.mark.parametrize("jtype, delta, extent, upper", [
    (JointType.REVOLUTE, 0.2, 1.0, np.pi / 2),
    (JointType.REVOLUTE, 1.0, 1.0, 2.5),
    (JointType.REVOLUTE, 2.0, 1.0, np.pi),
    (JointType.REVOLUTE, 3.5, 1.0, 3.5),  # never below the observed motion
    (JointType.PRISMATIC, 0.05, 0.5, 0.125),
    (JointType.PRISMATIC, 0.1, 0.2, 0.18),  # capped at 0.9 x the extent along the axis
    (JointType.PRISMATIC, 0.3, 0.2, 0.3),
])
def test_joint_limits_rule(jtype, delta, extent, upper):
    mesh = trimesh.creation.box([extent, 0.3, 0.3])
    joint = JointEstimate(jtype, np.array([1.0, 0, 0]), np.zeros(3), delta, 0.0, SolverStatus.CONVERGED)
    lower, got = joint_limits(joint, mesh, np.array([1.0, 0, 0]), ExportConfig())
    assert lower == 0.0 and got == pytest.approx(upper) and got >= delta


def test_inertials_are_density_times_volume(exported, cabinet):
    folder, result = exported
    base, parts = cabinet
    robot = yourdfpy.URDF.load(str(folder / "object.urdf"), build_scene_graph=False, load_meshes=False).robot
    links = {link.name: link for link in robot.links}
    for name, mesh in [("base", base)] + [(p.name, p.mesh) for p in parts]:
        assert result.masses_kg[name] == pytest.approx(DENSITY * mesh.volume, rel=1e-6)
        inertial = links[name].inertial
        assert inertial.mass == pytest.approx(DENSITY * mesh.volume, rel=1e-6)
        local = trimesh.load(folder / "meshes" / f"{name}.obj", force="mesh")
        np.testing.assert_allclose(inertial.origin[:3, 3], local.center_mass, atol=1e-6)
        assert np.all(np.linalg.eigvalsh(inertial.inertia) > 0)
    # The drawer is a 0.47 x 0.74 x 0.45 m solid box: Ixx = m (b^2 + c^2) / 12.
    m = DENSITY * 0.47 * 0.74 * 0.45
    assert links["drawer"].inertial.inertia[0, 0] == pytest.approx(m * (0.74**2 + 0.45**2) / 12, rel=1e-6)


@pytest.fixture(scope="module")
def exported_vhacd(cabinet, tmp_path_factory):
    base, parts = cabinet
    folder = tmp_path_factory.mktemp("export_vhacd") / "model"
    folder.mkdir()
    result = export_urdf(base, parts, folder, T_world_base=T_WORLD_OBJ,
                         cfg=ExportConfig(density_kg_m3=DENSITY, collision="vhacd"))
    return folder, result


@pytest.mark.parametrize("mode, coverage", [("boxes", 0.97), ("vhacd", 0.99)])
def test_base_pieces_cover_the_carcass_and_leave_the_drawer_room(mode, coverage, request):
    folder, result = request.getfixturevalue("exported" if mode == "boxes" else "exported_vhacd")
    carcass, drawer, _ = _cabinet_obj()  # object frame = base frame here
    pieces = [trimesh.load(p, force="mesh") for p in sorted((folder / "meshes").glob("base_collision_*.obj"))]
    rng = np.random.default_rng(0)

    def inside_any(points):
        hit = np.zeros(len(points), dtype=bool)
        for piece in pieces:
            signed = points @ piece.face_normals.T - np.einsum("ij,ij->i", piece.face_normals, piece.triangles[:, 0])
            hit |= signed.max(axis=1) <= 0
        return hit

    solid = rng.uniform(carcass.bounds[0], carcass.bounds[1], (20000, 3))
    solid = solid[carcass.contains(solid)]
    assert inside_any(solid).mean() > coverage  # boxes: 1 cm voxels on 2 cm walls
    # V-HACD alone bridges the cavity; the refined pieces (and the boxes, by construction) leave
    # the drawer's whole travel free.
    for d in (0.0, DRAWER_DELTA / 0.4):
        room = rng.uniform(drawer.bounds[0] + 0.001, drawer.bounds[1] - 0.001, (20000, 3)) + [d, 0, 0]
        assert not inside_any(room).any()


def test_export_says_when_vhacd_gives_nothing(tmp_path, monkeypatch):
    import vhacdx

    monkeypatch.setattr(vhacdx, "compute_vhacd", lambda *args, **kwargs: [])
    carcass, _, _ = _cabinet_obj()
    (tmp_path / "closed").mkdir()
    closed = export_urdf(carcass, [], tmp_path / "closed", cfg=ExportConfig(collision="vhacd"))
    # A closed mesh is then cut into pieces from scratch, and the result says so.
    assert closed.hull_fallback == [] and closed.n_collision_pieces["base"] > 5
    assert any("covered 0%" in note for note in closed.notes)
    # An open mesh cannot be cut (no volume): its collision is its convex hull, and that is recorded.
    opened = trimesh.Trimesh(carcass.vertices, carcass.faces[2:])
    (tmp_path / "open").mkdir()
    result = export_urdf(opened, [], tmp_path / "open", cfg=ExportConfig(collision="vhacd"))
    assert result.hull_fallback == ["base"] and result.n_collision_pieces == {"base": 1}
    assert any("convex hull" in note for note in result.notes)


def test_degenerate_parts_get_the_minimum_mass(tmp_path):
    carcass = trimesh.creation.box([0.5, 0.5, 0.5])
    foil = trimesh.creation.box(bounds=[[0.3, 0.0, 0.0], [0.4, 0.1, 1e-6]])  # closed, 1e-8 m^3
    flat = trimesh.Trimesh([[0.3, 0, 0], [0.3, 0.1, 0], [0.3, 0, 0.1]], [[0, 1, 2]])  # no volume at all
    joint = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0, 0]), None, 0.01, 0.0, SolverStatus.CONVERGED)
    parts = [ExportPart("foil", foil, joint), ExportPart("flat", flat, joint)]
    result = export_urdf(carcass, parts, tmp_path, cfg=ExportConfig(min_mass_kg=0.05, collision="vhacd"))
    for name in ("foil", "flat"):
        assert result.masses_kg[name] == pytest.approx(0.05)
        assert any(note.startswith(f"{name}:") and "0.05 kg" in note for note in result.notes)
    assert result.n_collision_pieces["flat"] == 0 and result.hull_fallback == ["flat"]
    assert yourdfpy.URDF.load(str(result.urdf), build_scene_graph=False, load_meshes=False).validate()


def test_box_collision_skips_what_is_not_a_volume(tmp_path):
    carcass = trimesh.creation.box([0.5, 0.5, 0.5])
    flat = trimesh.Trimesh([[0.3, 0, 0], [0.3, 0.1, 0], [0.3, 0, 0.1]], [[0, 1, 2]])
    joint = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0, 0]), None, 0.01, 0.0, SolverStatus.CONVERGED)
    result = export_urdf(carcass, [ExportPart("flat", flat, joint)], tmp_path)
    assert result.n_collision_pieces["flat"] == 0 and result.n_collision_pieces["base"] >= 1
    assert any(note.startswith("flat:") and "not a closed volume" in note for note in result.notes)
    assert yourdfpy.URDF.load(str(result.urdf), build_scene_graph=False, load_meshes=False).validate()


def test_export_rejects_bad_inputs_and_a_used_folder(tmp_path, cabinet):
    base, parts = cabinet
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(InvalidInputError, match="folder: expected an empty directory"):
        export_urdf(base, parts, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    backwards = ExportPart("drawer", parts[0].mesh, JointEstimate(JointType.PRISMATIC, parts[0].joint.axis, None, -0.1,
                                                                 0.0, SolverStatus.CONVERGED))
    with pytest.raises(InvalidInputError) as err:
        export_urdf(base, [backwards, parts[0], ExportPart("base", parts[1].mesh, parts[1].joint)], empty,
                    T_world_base=np.diag([1.0, 1.0, -1.0, 1.0]))
    message = str(err.value)
    assert "parts[0].joint.delta: expected >= 0" in message and "parts[1].name" in message
    assert "parts[2].name" in message and "T_world_base: expected a rigid" in message
    assert list(empty.iterdir()) == []


def test_unsafe_mesh_paths_fail_the_export_check(tmp_path):
    from siam.export.urdf import check_written

    (tmp_path / "object.urdf").write_text(
        '<robot name="o"><link name="base"><visual><geometry><mesh filename="../outside.obj"/></geometry>'
        "</visual></link></robot>")
    (tmp_path.parent / "outside.obj").write_text("v 0 0 0\n")
    with pytest.raises(ExportError, match="inside"):
        check_written(tmp_path / "object.urdf", [])


# --- verify ---------------------------------------------------------------------------------


def test_verify_passes_in_both_engines_and_writes_nothing(exported, capfd):
    folder, _ = exported
    before = _snapshot(folder)
    report = verify(VerifyConfig(urdf=folder / "object.urdf"))
    assert capfd.readouterr() == ("", ""), "the library prints nothing"
    assert report.passed, report.table()
    checks = {(r.engine, r.check) for r in report.rows}
    for engine in ("mujoco", "pybullet"):
        assert {(engine, c) for c in ("load", "gravity joint_drawer", "gravity joint_door", "sweep joint_drawer",
                                       "sweep joint_door", "replay")} == {c for c in checks if c[0] == engine}
    replay = [r for r in report.rows if r.check == "replay"]
    assert all(r.value is None and "skipped" in r.detail for r in replay)
    assert all(r.value < 5.0 for r in report.rows if r.check.startswith("sweep"))  # % of range short
    assert _snapshot(folder) == before
    table = report.table()
    assert table.splitlines()[0].split() == ["engine", "check", "result", "value", "unit", "detail"]
    assert table.splitlines()[-1].startswith("PASSED: 12 of 12")


def _look_at(eye, target):
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return _pose(np.stack([x, np.cross(z, x), z], axis=1), eye)  # OpenCV: x right, y down, z forward


def _observed_post_cloud(cabinet, K, T_world_cam):
    """Ground-truth post-interaction points: trimesh rays against the true moved meshes."""
    base, parts = cabinet
    moved = [p.mesh.copy().apply_transform(joint_transform(p.joint.type, p.joint.axis, p.joint.origin, p.joint.delta))
             for p in parts]
    scene = trimesh.util.concatenate([base, *moved])
    v, u = np.mgrid[0:K.height, 0:K.width]
    dirs_cam = np.stack([(u.ravel() - K.cx) / K.fx, (v.ravel() - K.cy) / K.fy, np.ones(u.size)], axis=1)
    dirs = dirs_cam @ T_world_cam[:3, :3].T
    points, _, _ = scene.ray.intersects_location(np.tile(T_world_cam[:3, 3], (len(dirs), 1)), dirs,
                                                 multiple_hits=False)
    return points


@pytest.fixture(scope="module")
def replay_spec(cabinet):
    K = CameraIntrinsics(160, 120, 130.0, 130.0, 79.5, 59.5)
    T_world_cam = T_WORLD_OBJ @ _look_at(np.array([1.7, -0.5, 0.6]), np.array([0.0, 0.0, 0.0]))
    observed = _observed_post_cloud(cabinet, K, T_world_cam)
    assert len(observed) > 3000
    return ReplaySpec(K=K, T_world_cam=T_world_cam, T_world_base=T_WORLD_OBJ,
                      joint_states={"joint_drawer": DRAWER_DELTA, "joint_door": DOOR_DELTA}, observed=observed)


def test_replay_round_trip(tmp_path, replay_spec):
    assert read_replay(tmp_path) is None
    write_replay(tmp_path, replay_spec)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.json", "replay_points.npy"]
    got = read_replay(tmp_path)
    assert got.K == replay_spec.K and got.joint_states == replay_spec.joint_states
    np.testing.assert_array_equal(got.observed, replay_spec.observed)
    np.testing.assert_array_equal(got.T_world_cam, replay_spec.T_world_cam)


def test_replay_of_the_true_view_is_close(model_copy, replay_spec):
    write_replay(model_copy, replay_spec)
    report = verify(VerifyConfig(urdf=model_copy / "object.urdf"))
    assert report.passed, report.table()
    rows = [r for r in report.rows if r.check == "replay"]
    assert [r.engine for r in rows] == ["mujoco", "pybullet"]
    assert all(r.value < 1.0 for r in rows), report.table()  # mm: the same surfaces, the same rays


def test_replay_of_a_shifted_view_fails(model_copy, replay_spec):
    shift = 0.05 * replay_spec.T_world_cam[:3, 2]  # 5 cm along the optical axis
    spec = ReplaySpec(replay_spec.K, replay_spec.T_world_cam, replay_spec.T_world_base, replay_spec.joint_states,
                      replay_spec.observed + shift)
    write_replay(model_copy, spec)
    report = verify(VerifyConfig(urdf=model_copy / "object.urdf"))
    rows = [r for r in report.rows if r.check == "replay"]
    assert not report.passed and all(not r.passed and r.value > 30.0 for r in rows), report.table()
    assert all(r.passed for r in report.rows if r.check != "replay")


def test_the_replay_tolerance_allows_for_the_depth_noise_the_model_measured(tmp_path, replay_spec):
    from dataclasses import replace

    from siam.export.verify import _replay_tolerance

    write_replay(tmp_path, replace(replay_spec, depth_noise_z2=0.005))
    got = read_replay(tmp_path)
    assert got.depth_noise_z2 == 0.005
    z2 = np.mean(apply(np.linalg.inv(got.T_world_cam), got.observed)[:, 2] ** 2)
    tolerance, why = _replay_tolerance(got, VerifyConfig(urdf=tmp_path / "x.urdf"))
    assert tolerance == pytest.approx(15.0 + 1000 * 0.8 * 0.003 * z2) and "depth noise" in why
    assert _replay_tolerance(got, VerifyConfig(urdf=tmp_path / "x.urdf", noise_aware=False))[0] == 15.0
    assert _replay_tolerance(replace(got, depth_noise_z2=0.001), VerifyConfig(urdf=tmp_path / "x.urdf"))[0] == 15.0
    doc = json.loads((tmp_path / "replay.json").read_text())
    (tmp_path / "replay.json").write_text(json.dumps({**doc, "depth_noise_z2": "loud"}))
    with pytest.raises(InvalidInputError, match="depth_noise_z2"):
        read_replay(tmp_path)


def test_a_carcass_colliding_as_its_hull_blocks_the_drawer(model_copy):
    """The failure convex decomposition prevents: the sweep check must catch it in both engines."""
    urdf_path = model_copy / "object.urdf"
    carcass, _, _ = _cabinet_obj()
    carcass.convex_hull.export(model_copy / "meshes" / "base_hull.obj")
    root = etree.parse(str(urdf_path)).getroot()
    base = root.find("link[@name='base']")
    for collision in base.findall("collision"):
        base.remove(collision)
    collision = etree.SubElement(base, "collision", name="hull")
    etree.SubElement(etree.SubElement(collision, "geometry"), "mesh", filename="meshes/base_hull.obj")
    urdf_path.write_bytes(etree.tostring(root))
    report = verify(VerifyConfig(urdf=urdf_path))
    blocked = [r for r in report.rows if r.check == "sweep joint_drawer"]
    assert len(blocked) == 2 and not any(r.passed for r in blocked), report.table()
    assert not report.passed


def test_a_flap_falls_open_under_gravity_within_its_limits(tmp_path):
    """An oven-like flap hinged at its bottom edge, tipped 10 degrees out at joint 0: gravity
    swings it down onto its upper limit, and the sweep still lifts it back against gravity."""
    base = trimesh.creation.box(bounds=[[-0.3, -0.3, 0.0], [0.3, 0.3, 0.6]])
    flap = trimesh.creation.box(bounds=[[0.31, -0.25, 0.05], [0.33, 0.25, 0.55]])
    hinge = np.array([0.31, 0.0, 0.05])
    tip = joint_transform(JointType.REVOLUTE, np.array([0.0, 1.0, 0.0]), hinge, np.radians(10))
    joint = JointEstimate(JointType.REVOLUTE, np.array([0.0, 1.0, 0.0]), hinge, 0.2, 0.0, SolverStatus.CONVERGED)
    export_urdf(base, [ExportPart("flap", flap.apply_transform(tip), joint)], tmp_path)
    report = verify(VerifyConfig(urdf=tmp_path / "object.urdf"))
    assert report.passed, report.table()
    falls = [r for r in report.rows if r.check == "gravity joint_flap"]
    assert len(falls) == 2 and all(r.value > 0.5 for r in falls), report.table()  # rad/s: it did swing


class _StuckSim:
    """A fake engine whose joints never move, or whose state turns NaN."""

    dt = 0.01

    def __init__(self, nan=False):
        self.nan = nan

    def reset(self, q):
        self.q = np.array(q, float)

    def step(self, targets):
        if self.nan:
            self.q[:] = np.nan

    def state(self):
        return self.q.copy(), np.zeros_like(self.q)


def _fake_model():
    return _Model(urdf=None, xml=b"", mesh_paths={}, joints=[_Joint("j", "prismatic", 0.0, 0.2)], visuals={}, root="base")


def test_checks_fail_for_a_stuck_or_exploding_joint():
    cfg = VerifyConfig(urdf=None, sweep_s=1.0, gravity_s=0.1)
    (row,) = _check_sweep("fake", _StuckSim(), _fake_model(), cfg)
    assert not row.passed and row.value == pytest.approx(100.0)
    (row,) = _check_gravity("fake", _StuckSim(nan=True), _fake_model(), cfg)
    assert not row.passed and "non-finite" in row.detail
    (row,) = _check_gravity("fake", _StuckSim(), _fake_model(), cfg)
    assert row.passed and row.value == 0.0


def test_report_passes_only_when_every_row_does():
    ok = CheckRow("mujoco", "load", True, None, "", "")
    bad = CheckRow("pybullet", "sweep j", False, 40.0, "% range short", "stuck")
    assert VerifyReport([ok]).passed and not VerifyReport([ok, bad]).passed
    lines = VerifyReport([ok, bad]).table().splitlines()
    assert lines[-1] == "FAILED: 1 of 2 checks passed"
    assert len({line.index("pass") if "pass" in line else line.index("FAIL") for line in lines[2:4]}) == 1


# --- verify: bad inputs ---------------------------------------------------------------------


def test_verify_rejects_a_missing_urdf(tmp_path):
    with pytest.raises(InvalidInputError, match="expected an existing URDF file"):
        verify(VerifyConfig(urdf=tmp_path / "nope.urdf"))


def test_verify_rejects_broken_xml(model_copy):
    urdf = model_copy / "object.urdf"
    urdf.write_text(urdf.read_text()[:-40])
    before = _snapshot(model_copy)
    with pytest.raises(ObjectFormatError, match="does not parse"):
        verify(VerifyConfig(urdf=urdf))
    assert _snapshot(model_copy) == before


@pytest.mark.parametrize("filename, message", [
    ("../outside.obj", "expected a path inside"),
    ("ABSOLUTE", "absolute path"),
    ("meshes/missing.obj", "expected an existing file"),
    ("package://object/meshes/base.obj", "a URL"),
])
def test_verify_rejects_mesh_references_outside_or_missing(model_copy, filename, message):
    (model_copy.parent / "outside.obj").write_text((model_copy / "meshes" / "door.obj").read_text())
    if filename == "ABSOLUTE":
        filename = str((model_copy / "meshes" / "door.obj").resolve())
    urdf = model_copy / "object.urdf"
    root = etree.parse(str(urdf)).getroot()
    root.find("link[@name='door']/visual/geometry/mesh").set("filename", filename)
    urdf.write_bytes(etree.tostring(root))
    before = _snapshot(model_copy)
    with pytest.raises(ObjectFormatError, match=message) as err:
        verify(VerifyConfig(urdf=urdf))
    assert filename in str(err.value) and str(urdf) in str(err.value)
    assert _snapshot(model_copy) == before


def test_verify_rejects_a_model_without_movable_joints(model_copy):
    urdf = model_copy / "object.urdf"
    root = etree.parse(str(urdf)).getroot()
    for joint in root.findall("joint"):
        joint.set("type", "fixed")
    urdf.write_bytes(etree.tostring(root))
    before = _snapshot(model_copy)
    with pytest.raises(ObjectFormatError, match="movable .* joint, got fixed"):
        verify(VerifyConfig(urdf=urdf))
    assert _snapshot(model_copy) == before


def test_verify_rejects_unknown_engines_and_bad_replays(model_copy, replay_spec):
    urdf = model_copy / "object.urdf"
    with pytest.raises(UnknownNameError, match="gazebo"):
        verify(VerifyConfig(urdf=urdf, engines=("mujoco", "gazebo")))
    write_replay(model_copy, ReplaySpec(replay_spec.K, replay_spec.T_world_cam, replay_spec.T_world_base,
                                        {"joint_lid": 0.1}, replay_spec.observed))
    with pytest.raises(InvalidInputError, match="joint_states.*joint_lid"):
        verify(VerifyConfig(urdf=urdf))
    (model_copy / "replay.json").write_text('{"format": "siam-replay", "format_version": 1, "T_world_cam": [1]}')
    with pytest.raises(InvalidInputError) as err:
        read_replay(model_copy)
    assert "intrinsics" in str(err.value) and "T_world_cam" in str(err.value) and "joint_states" in str(err.value)


def test_engine_load_failure_is_a_failed_row(model_copy, monkeypatch):
    class Broken:
        def __init__(self, model, cfg):
            raise RuntimeError("no such engine build")

    class Rows:
        def __init__(self):
            self.rows, self.checks = [], []

        def start(self, check):
            self.checks.append(check)

        def add(self, row):
            self.rows.append(row)

    # siam.export.verify is also the function's name; fetch the module itself. The engine runs
    # in this process here (verify would run it in a child, which has the real ENGINES).
    module = importlib.import_module("siam.export.verify")
    monkeypatch.setitem(module.ENGINES, "mujoco", Broken)
    channel = Rows()
    module._check_engine(channel, "mujoco", module._read_model(model_copy / "object.urdf"), None,
                         VerifyConfig(urdf=model_copy / "object.urdf", engines=("mujoco",)))
    assert channel.checks == ["load"]
    assert [(r.check, r.passed) for r in channel.rows] == [("load", False)] and "no such engine" in channel.rows[0].detail


# --- colours ----------------------------------------------------------------------------------


def test_a_textured_visual_mesh_shows_each_face_its_colour(tmp_path):
    from PIL import Image

    from siam.export.texture import face_atlas, write_textured_obj

    mesh = trimesh.creation.icosphere(subdivisions=2)
    rng = np.random.default_rng(0)
    colours = rng.integers(0, 256, (len(mesh.vertices), 3), dtype=np.uint8)
    image, uv = face_atlas(mesh, colours)
    h, w = image.shape[:2]
    px = np.floor(uv * [w, -h] + [0, h]).astype(int)  # OBJ v runs up from the bottom row
    expected = np.round(colours[mesh.faces].astype(float).mean(axis=1))
    assert np.array_equal(image[px[:, 1], px[:, 0]], expected)
    files = write_textured_obj(mesh, colours, tmp_path / "ball.obj")
    assert [f.name for f in files] == ["ball.obj", "ball.mtl", "ball.png"] and all(f.is_file() for f in files)
    back = trimesh.load(files[0], process=False)
    assert np.allclose(back.area, mesh.area) and np.array_equal(np.asarray(Image.open(files[2])), image)


def test_coloured_export_loads_with_its_textures_in_mujoco(cabinet, tmp_path):
    import mujoco

    from siam.mjcf import MUJOCO_NAME, write_mujoco_model

    base, parts = cabinet
    red = [np.tile(np.array([200, 30, 30], np.uint8), (len(p.mesh.vertices), 1)) for p in parts]
    coloured = [ExportPart(p.name, p.mesh, p.joint, c) for p, c in zip(parts, red)]
    folder = tmp_path / "model"
    folder.mkdir()
    grey = np.full((len(base.vertices), 3), 90, np.uint8)
    result = export_urdf(base, coloured, folder, T_world_base=T_WORLD_OBJ, base_colours=grey)
    assert (folder / "meshes" / "drawer.png").is_file() and (folder / "meshes" / "base.mtl").is_file()
    xml = write_mujoco_model(result.urdf)
    assert xml == folder / MUJOCO_NAME and str(folder) not in xml.read_text()  # relative paths: the folder may move
    moved = tmp_path / "elsewhere"
    shutil.move(folder, moved)
    m = mujoco.MjModel.from_xml_path(str(moved / MUJOCO_NAME))
    assert m.ntex == 3 and m.nmat == 3 and m.njnt == 2
    textured = {m.geom(i).name or m.mesh(m.geom_dataid[i]).name for i in range(m.ngeom) if m.geom_matid[i] >= 0}
    assert len(textured) == 3  # the visual geom of each link, not its collision pieces
    bad = ExportPart("drawer", parts[0].mesh, parts[0].joint, np.zeros((3, 3), np.uint8))
    other = tmp_path / "bad"
    other.mkdir()
    with pytest.raises(InvalidInputError, match=r"parts\[0\].colours: expected a \d+ x 3 uint8"):
        export_urdf(base, [bad], other)


def test_psnr_and_ssim_on_the_masked_pixels():
    from siam.evaluate.appearance import psnr_db, ssim

    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    mask = np.zeros((40, 50), bool)
    mask[10:30, 10:40] = True
    assert psnr_db(a, a, mask) == float("inf") and ssim(a, a, mask) == pytest.approx(1.0)
    b = a.astype(int)
    b[mask] += np.where(b[mask] < 128, 10, -10)  # every masked value 10 off: MSE 100
    b = b.astype(np.uint8)
    b[~mask] = 0  # what lies outside the mask does not count
    assert psnr_db(a, b, mask) == pytest.approx(10 * np.log10(255**2 / 100))
    assert 0.5 < ssim(a, b, mask) < 1.0
