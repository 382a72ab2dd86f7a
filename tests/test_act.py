"""The interaction prior and the grasp proposers: no ground truth reaches them, the same frame
gives the same proposals however it arrives, bad frames are named errors."""

import ast
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import siam.act
from siam.act import ProposeConfig, Proposer, estimate_normals
from siam.act.prior import PriorOutput
from siam.capture import read_capture, read_frame_file, write_frame
from siam.cli import main
from siam.errors import InvalidInputError, NothingLikelyMovableError, NotVisibleError
from siam.perceive.cloud import CloudConfig
from siam.pipeline import SimulateConfig, propose_on_frame, simulate
from siam.types import GraspSource, PointCloud

ACT = Path(siam.act.__file__).parent


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_the_proposer_never_sees_the_simulator_or_ground_truth():
    for path in ACT.glob("*.py"):
        text = path.read_text()
        assert not any(m.startswith(("siam.sim", "siam.capture", "siam.objects", "siam.truth", "siam.evaluate",
                                     "mujoco")) for m in _imports(path)), path
        assert "gt/" not in text and "labels" not in text, path


def test_normals_of_a_plane_face_the_camera():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.3, 0.3, (400, 2)), np.zeros(400)]
    n = estimate_normals(pts, np.array([0.1, 0.0, 1.0]))
    assert np.all(n[:, 2] > 0.99)
    n = estimate_normals(pts, np.array([0.1, 0.0, -1.0]))
    assert np.all(n[:, 2] < -0.99)


def _front_with_a_handle(rng) -> PointCloud:
    """A 0.5 x 0.5 m front at x = 0 facing +x, with a bar handle 4 cm proud of it."""
    front = np.c_[np.zeros(1500), rng.uniform(-0.25, 0.25, 1500), rng.uniform(0.2, 0.7, 1500)]
    bar = np.c_[rng.uniform(0.035, 0.045, 120), rng.uniform(0.1, 0.2, 120), rng.uniform(0.5, 0.51, 120)]
    return PointCloud(points=np.vstack([front, bar]), colors=np.full((1620, 3), 0.5))


def test_the_heuristic_grasps_what_protrudes_and_pulls_it_out():
    cloud = _front_with_a_handle(np.random.default_rng(1))
    T = np.eye(4)
    T[:3, 3] = [1.2, 0.0, 0.6]
    (best, *_) = Proposer("heuristic").candidates(cloud, cloud, T)
    assert best.point[0] > 0.03 and 0.1 <= best.point[1] <= 0.2  # on the handle
    assert best.direction[0] > 0.99 and best.primitive == "pull"
    assert best.pregrasp[0] > best.point[0] + 0.09


def test_random_proposals_are_seeded_and_off_the_surface():
    cloud = _front_with_a_handle(np.random.default_rng(1))
    T = np.eye(4)
    T[:3, 3] = [1.2, 0.0, 0.6]
    a = Proposer("random").candidates(cloud, cloud, T, np.random.default_rng(5))
    b = Proposer("random").candidates(cloud, cloud, T, np.random.default_rng(5))
    assert [c.point.tolist() for c in a] == [c.point.tolist() for c in b] and len(a) == 5
    assert all(c.direction @ c.normal >= 0 for c in a)


def test_a_blocked_approach_is_never_proposed():
    """A shelf sticks out 4-20 cm from the front at z = 0.5 m: the fingers cannot come in along it."""
    rng = np.random.default_rng(2)
    front = np.c_[np.zeros(2000), rng.uniform(-0.25, 0.25, 2000), rng.uniform(0.0, 1.0, 2000)]
    shelf = np.c_[rng.uniform(0.04, 0.2, 1500), rng.uniform(-0.25, 0.25, 1500), np.full(1500, 0.5)]
    shelf = shelf[np.argsort(shelf[:, 0])]
    slab = np.vstack([front, shelf])
    cloud = PointCloud(points=slab, colors=np.full((len(slab), 3), 0.5))
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 1.5]
    found = Proposer("random", ProposeConfig(top_k=30, nms_m=0.01, nms_share=0.0)).candidates(
        cloud, cloud, T, np.random.default_rng(0))
    on_front = [c for c in found if c.point[0] < 0.01]
    assert len(on_front) > 10
    assert not any(abs(c.point[2] - 0.5) < 0.02 for c in on_front)  # along the shelf


def _grid_front(y0: float, y1: float) -> np.ndarray:
    """Points of a front at x = 0 from z = 0.2 to 0.7 m, 1.25 cm apart: evenly spread, as the
    farthest-point sample the proposer runs on is."""
    return np.array([[0.0, y, z] for y in np.arange(y0, y1, 0.0125) for z in np.arange(0.2, 0.7, 0.0125)])


def test_a_face_found_rigid_is_ruled_out_and_only_it():
    """A grasp held the front's top left and it moved neither way: the whole front is ruled out
    (its far corner too, 60 cm away: a face is one body as far as it runs on; and its points whose
    normals tilted), the handle 4 cm proud of it and a second front on the same plane across a
    10 cm gap are not, and from a view that does not see that point nothing is ruled out."""
    rng = np.random.default_rng(1)
    cloud = _front_with_a_handle(rng)
    bar = cloud.points[1500:]
    pts = np.vstack([_grid_front(-0.25, 0.25), bar, _grid_front(0.35, 0.6)])
    eye = np.array([1.2, 0.0, 0.6])
    normals = estimate_normals(pts, eye)
    tilted = np.nonzero((np.abs(pts[:, 1]) < 0.01) & (np.abs(pts[:, 2] - 0.3) < 0.01) & (pts[:, 0] < 1e-6))[0]
    normals[tilted] = [0.8, 0.6, 0.0]  # normals estimated across a seam or a hole
    cfg = ProposeConfig()
    ruled = siam.act.rigid_faces(pts, normals, (np.array([0.0, -0.2, 0.65]),), cfg)
    on_front = (pts[:, 0] < 1e-6) & (pts[:, 1] < 0.3)
    assert ruled[on_front].all() and len(tilted) and ruled[on_front & (pts[:, 1] > 0.2) & (pts[:, 2] < 0.25)].all()
    assert not ruled[pts[:, 0] > 0.03].any()  # the handle
    assert not ruled[pts[:, 1] > 0.3].any()  # the other front
    assert not siam.act.rigid_faces(pts, normals, (np.array([-0.5, 0.0, 0.5]),), cfg).any()
    pts = np.vstack([_grid_front(-0.25, 0.25), bar])
    cloud = PointCloud(points=pts, colors=np.full((len(pts), 3), 0.5))
    on_front = pts[:, 0] < 1e-6
    T = np.eye(4)
    T[:3, 3] = eye
    everywhere = tuple(np.array([0.0, y, z]) for y in (-0.15, 0.15) for z in (0.3, 0.6))
    best = Proposer("heuristic").candidates(cloud, cloud, T, rigid=everywhere)[0]
    assert best.point[0] > 0.03  # the handle stays
    flat = PointCloud(points=pts[on_front], colors=cloud.colors[on_front])
    with pytest.raises(NotVisibleError, match="already found rigid"):
        Proposer("heuristic").candidates(flat, flat, T, rigid=everywhere)


def test_no_candidate_beside_a_grasp_found_rigid():
    """The handle itself was held and found rigid: its other faces, within the suppression radius
    of that grasp, are not the next place to try; the front farther away is."""
    cloud = _front_with_a_handle(np.random.default_rng(1))
    T = np.eye(4)
    T[:3, 3] = [1.2, 0.0, 0.6]
    held = np.array([0.045, 0.15, 0.505])
    found = Proposer("random", ProposeConfig(top_k=30)).candidates(cloud, cloud, T, np.random.default_rng(0),
                                                                   rigid=(held,))
    assert len(found) > 3 and all(np.linalg.norm(c.point - held) >= ProposeConfig().nms_m for c in found)
    assert not any(c.point[0] > 0.03 for c in found)  # nothing left on the handle


class _SpeckledPrior:
    """The interaction prior's outputs fixed for a test: every 10th point likely movable, the
    points around each unlikely (a part seen by too few points)."""

    def predict(self, points, colors, normals, eye, floor_z):
        movable = np.where(np.arange(len(points)) % 10 == 0, 0.9, 0.1)
        return PriorOutput(movable=movable, grasp=np.full(len(points), 0.9),
                           joint_type=np.tile([0.0, 1.0, 0.0], (len(points), 1)), direction=normals.copy())


def test_no_point_likely_movable_with_its_neighbours_is_nothing_likely_movable():
    """The best point passes the movable-part threshold but no point's neighbourhood does: the
    view is as unsure as one with no likely point (the robot may still act on the likeliest side
    with the threshold dropped), and the error says so, not that no approach was free."""
    pts = _grid_front(-0.25, 0.25)
    cloud = PointCloud(points=pts, colors=np.full((len(pts), 3), 0.5))
    T = np.eye(4)
    T[:3, 3] = [1.2, 0.0, 0.45]
    proposer = Proposer("learned")
    proposer.prior = _SpeckledPrior()
    with pytest.raises(NothingLikelyMovableError, match="8 nearest points all reach a movable-part probability") as exc:
        proposer.candidates(cloud, cloud, T)
    assert "free approach" not in str(exc.value) and exc.value.best == pytest.approx(0.1)
    assert len(proposer.with_config(min_movable=0.0).candidates(cloud, cloud, T)) >= 1


class _FlatPrior:
    """The interaction prior's outputs fixed for a test: every point equally likely movable."""

    def __init__(self, movable: float) -> None:
        self.movable = movable

    def predict(self, points, colors, normals, eye, floor_z):
        return PriorOutput(movable=np.full(len(points), self.movable), grasp=np.full(len(points), 0.9),
                           joint_type=np.tile([0.0, 1.0, 0.0], (len(points), 1)), direction=normals.copy())


def test_what_other_views_made_of_a_surface_is_averaged_in():
    """A front the prior finds likely movable (0.7) from one side and unlikely (0.1) from another:
    averaged, no point reaches 0.5 and the view offers nothing likely; the error says the earlier
    view was counted. A point the other view saw on a surface turned the other way, or farther
    than ``other_views_m``, keeps its own probability, and with ``other_views_m`` 0 each view
    stands alone."""
    from siam.act.propose import mean_over_views

    pts = _grid_front(-0.25, 0.25)
    cloud = PointCloud(points=pts, colors=np.full((len(pts), 3), 0.5))
    T_front, T_side = np.eye(4), np.eye(4)
    T_front[:3, 3], T_side[:3, 3] = [1.2, 0.0, 0.45], [1.0, 0.8, 0.45]
    proposer = Proposer("learned", ProposeConfig(other_views_m=0.03))
    proposer.prior = _FlatPrior(0.1)
    other = proposer.opinion(cloud, T_side)
    assert len(other.points) == len(pts) and np.allclose(other.movable, 0.1) and np.all(other.normals[:, 0] > 0.99)
    proposer.prior = _FlatPrior(0.7)
    assert proposer.candidates(cloud, cloud, T_front)[0].score == pytest.approx(0.7 * 0.9)
    with pytest.raises(NothingLikelyMovableError, match="averaged with 1 earlier view"):
        proposer.candidates(cloud, cloud, T_front, others=(other,))
    assert proposer.with_config(other_views_m=0.0).candidates(cloud, cloud, T_front, others=(other,))
    n = estimate_normals(pts, T_front[:3, 3])
    mean = mean_over_views(pts, n, np.full(len(pts), 0.7), (other,), 0.03)
    assert np.allclose(mean, 0.4)
    flipped = siam.act.ViewOpinion(other.points, -other.normals, other.movable)
    assert np.allclose(mean_over_views(pts, n, np.full(len(pts), 0.7), (flipped,), 0.03), 0.7)
    far = siam.act.ViewOpinion(other.points + [0.05, 0.0, 0.0], other.normals, other.movable)
    assert np.allclose(mean_over_views(pts, n, np.full(len(pts), 0.7), (far,), 0.03), 0.7)


def test_the_robot_averages_in_what_it_made_of_its_earlier_frames(small_capture):
    """The robot's proposer keeps what the prior made of every frame it was given, once each (a
    frame that offers nothing included), and hands the earlier ones to the next frame's proposals;
    the heuristic, or a distance of 0, keeps none."""
    from siam.pipeline import _opinions_besides, _proposable_object

    pre = read_capture(small_capture.capture_dir).pre
    obj = _proposable_object(pre, CloudConfig())
    again = replace(pre)
    proposer, opinions = Proposer("learned", ProposeConfig(other_views_m=0.03)), []
    assert _opinions_besides(opinions, proposer, pre, obj) == () and len(opinions) == 1
    assert _opinions_besides(opinions, proposer, pre, obj) == () and len(opinions) == 1
    others = _opinions_besides(opinions, proposer, again, obj)
    assert len(others) == 1 and len(opinions) == 2 and np.allclose(others[0].movable, opinions[0][1].movable)
    assert _opinions_besides([], Proposer("heuristic"), pre, obj) == ()
    assert _opinions_besides([], proposer.with_config(other_views_m=0.0), pre, obj) == ()


def test_no_movable_part_in_view_is_a_named_error(small_capture):
    cap = read_capture(small_capture.capture_dir)
    strict = Proposer("learned", ProposeConfig(min_movable=1.0))
    with pytest.raises(NotVisibleError, match="no movable part in view"):
        propose_on_frame(strict, cap.pre, CloudConfig(), np.random.default_rng(0))
    empty = replace(cap.pre, depth=np.zeros_like(cap.pre.depth))
    with pytest.raises(NotVisibleError, match="nothing to propose on"):
        propose_on_frame(Proposer("learned"), empty, CloudConfig(), np.random.default_rng(0))


def test_a_frame_relaxed_after_rigid_grasps_is_proposed_again(small_capture, tmp_path):
    """Every likely candidate found rigid and no other side to look from: the robot asks for the
    likeliest candidate left, and the proposer proposes that frame again without its threshold."""
    from types import SimpleNamespace

    from siam.pipeline import _proposing_grasp_fn
    from siam.sim.interaction import _less_likely_grasp

    pre = read_capture(small_capture.capture_dir).pre
    cfg = SimulateConfig(out=tmp_path / "unused", grasp="learned", propose=ProposeConfig(min_movable=1.0))
    grasp_fn = _proposing_grasp_fn(cfg, np.random.default_rng(0))
    with pytest.raises(NotVisibleError, match="no movable part in view"):
        grasp_fn(None, pre)
    rigid = (np.array([9.0, 9.0, 9.0]),)  # a face out of view: rules out nothing here
    attempts = [{}]
    grasp, action = _less_likely_grasp(None, grasp_fn, SimpleNamespace(pre=pre), rigid, attempts, "none likely")
    assert grasp is not None and grasp.source == GraspSource.LEARNED and "less likely" in action
    assert "then" not in attempts[-1]


def _same(a, b):
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.point, y.point)
        np.testing.assert_array_equal(x.pull, y.pull)
        assert x.score == y.score and x.source == y.source == GraspSource.LEARNED


def test_labels_and_ground_truth_change_nothing(small_capture, tmp_path):
    proposer = Proposer("learned")
    rng = np.random.default_rng(0)
    labelled = read_capture(small_capture.capture_dir, with_labels=True).pre
    assert labelled.labels is not None
    blind_dir = tmp_path / "no_gt"
    shutil.copytree(small_capture.capture_dir, blind_dir, ignore=shutil.ignore_patterns("gt"))
    blind = read_capture(blind_dir).pre
    _same(propose_on_frame(proposer, labelled, CloudConfig(), rng), propose_on_frame(proposer, blind, CloudConfig(), rng))


def test_a_frame_written_and_read_back_gives_the_same_proposals(small_capture, tmp_path):
    proposer = Proposer("learned")
    pre = read_capture(small_capture.capture_dir).pre
    again = read_frame_file(write_frame(pre, tmp_path / "frame"))
    np.testing.assert_array_equal(again.depth, pre.depth)
    rng = np.random.default_rng(0)
    _same(propose_on_frame(proposer, pre, CloudConfig(), rng), propose_on_frame(proposer, again, CloudConfig(), rng))


def test_siam_propose_writes_json_and_a_picture(small_capture, tmp_path, capsys):
    out = tmp_path / "prop"
    assert main(["propose", str(small_capture.capture_dir), "--out", str(out)]) == 0
    doc = json.loads((out / "proposals.json").read_text())
    assert doc["grasp_source"] == "learned" and 1 <= len(doc["candidates"]) <= 5
    first = doc["candidates"][0]
    assert first["rank"] == 1 and first["primitive"] in ("pull", "push", "lift")
    assert np.isclose(np.linalg.norm(first["approach"]), 1.0, atol=1e-4)
    assert (out / "proposals.png").stat().st_size > 1000
    frame_dir = tmp_path / "frame"
    write_frame(read_capture(small_capture.capture_dir).pre, frame_dir)
    assert main(["propose", str(frame_dir), "--out", str(tmp_path / "prop2")]) == 0
    assert json.loads((tmp_path / "prop2" / "proposals.json").read_text())["candidates"] == doc["candidates"]


def test_siam_propose_bad_inputs(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["propose", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "capture.json" in capsys.readouterr().err and not (tmp_path / "o").exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "frame.json").write_text(json.dumps({"format": "siam-frame", "depth_scale_m": 0.001}))
    assert main(["propose", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "intrinsics" in err and "field is missing" in err and not (tmp_path / "o").exists()
    assert sorted(p.name for p in bad.iterdir()) == ["frame.json"]


def test_missing_weights_are_named(tmp_path):
    with pytest.raises(InvalidInputError, match="prior weights do not exist"):
        Proposer("learned", ProposeConfig(weights=tmp_path / "none.pt"))


def test_the_learned_prior_acts_without_the_oracle(tmp_path):
    """The robot grasps where the prior says, from its own pre frame: the capture says so."""
    r = simulate(SimulateConfig(out=tmp_path / "cap", category="safe", seed=1, views=0, width=160, height=120,
                                size="tabletop", robot="fixed", grasp="learned"))
    doc = json.loads((r.capture_dir / "capture.json").read_text())
    assert doc["grasp_source"] == "learned"
    assert all(a["grasp_source"] == "learned" and a["part"] is None for a in doc["attempts"])
    assert r.moved and r.moved_fraction >= 0.05


def test_part_needs_the_oracle(tmp_path, capsys):
    assert main(["simulate", "--category", "box", "--part", "lid", "--out", str(tmp_path / "o")]) == 2
    assert "--grasp oracle" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_prior_views_do_not_depend_on_the_workers_and_train(tmp_path):
    from siam.act.train import PriorTrainConfig, train_prior
    from siam.generate import GenerateConfig, generate_pairs

    small = GenerateConfig(out=tmp_path / "one", split="prior", n=6, pairs_per_object=3, width=160, height=120,
                           size="tabletop", workers=0)
    one = generate_pairs(small)
    two = generate_pairs(replace(small, out=tmp_path / "two", workers=2))
    a, b = np.load(one / "views.npz"), np.load(two / "views.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files) and len(a["points"]) == 6
    # A larger dataset in the same folder keeps the objects rendered and adds the next ones.
    before = {p.name: p.stat().st_mtime_ns for p in (one / "objects").glob("[!.]*.json")}
    generate_pairs(replace(small, n=9))
    c = np.load(one / "views.npz")
    assert len(c["points"]) == 9 and np.array_equal(c["points"][:6], a["points"])
    assert all((one / "objects" / n).stat().st_mtime_ns == t for n, t in before.items())
    # A dataset of the objects from the second on: the same views of them, and its recipe says so.
    later = generate_pairs(replace(small, out=tmp_path / "later", n=3, first_object=1))
    b = np.load(later / "views.npz")
    assert b["seed"].min() == 1 and all(np.array_equal(b["points"][b["seed"] == k], a["points"][a["seed"] == k])
                                        for k in (1, 2))
    from siam.outputs import generate_flags
    assert generate_flags(json.loads((later / "config.json").read_text())["config"]) == "--first-object 1"
    movable = a["movable"] > 0
    assert movable.any() and (~movable).any()
    assert np.allclose(np.linalg.norm(a["direction"][movable], axis=1), 1.0, atol=1e-4)
    assert np.all(a["grasp"][~movable] == 0) and a["grasp"].max() == 1.0
    assert set(np.unique(a["jtype"][movable])) <= {1, 2} and np.all(a["jtype"][~movable] == 0)
    out = train_prior(PriorTrainConfig(data=one, out=tmp_path / "w" / "prior.pt", iterations=20, batch=2, threads=1))
    recipe = json.loads(out.with_suffix(".json").read_text())
    assert recipe["command"].startswith("siam generate --split prior") and len(recipe["log"]) == 1
    # One object (every view of it) is held out and scored, never trained on.
    held = recipe["held_out"][-1]["val_views"]
    assert held >= 1 and recipe["views"] + held == 9
    assert 0.0 <= recipe["held_out"][-1]["val_movable_auc"] <= 1.0
    assert Proposer("learned", ProposeConfig(weights=out)).prior is not None
    # Two datasets train together when their objects differ; the recipe makes both.
    with pytest.raises(InvalidInputError, match=r"later share 2 objects \(seeds 1-2\)"):
        train_prior(PriorTrainConfig(data=(one, later), out=tmp_path / "w" / "both.pt", iterations=2, batch=2))
    assert not (tmp_path / "w" / "both.pt").exists()
    far = generate_pairs(replace(small, out=tmp_path / "far", n=3, first_object=10))
    both = train_prior(PriorTrainConfig(data=(one, far), out=tmp_path / "w" / "both.pt", iterations=20, batch=2,
                                        threads=1))
    recipe = json.loads(both.with_suffix(".json").read_text())
    assert recipe["views"] + recipe["held_out"][-1]["val_views"] == 12
    assert recipe["command"].count("siam generate --split prior") == 2
    assert f"--first-object 10 --out {far}" in recipe["command"] and f"--data {one} {far}" in recipe["command"]
    assert len(recipe["data_config"]) == 2


def test_held_out_objects_and_recolouring():
    from siam.act.train import _auc, _recolour, split_objects

    seeds = np.repeat(np.arange(20), 3)
    held = split_objects(seeds, 0.1)
    assert held.sum() == 6 and len(np.unique(seeds[held])) == 2  # every view of two objects
    assert not split_objects(seeds, 0.0).any()
    assert _auc(np.array([True, False, True]), np.array([0.9, 0.1, 0.8])) == 1.0
    assert np.isnan(_auc(np.array([True, True]), np.array([0.2, 0.3])))
    rng = np.random.default_rng(0)
    colours = rng.random((50, 3))
    out = [_recolour(colours, rng) for _ in range(40)]
    assert all(o.shape == colours.shape and o.min() >= 0 and o.max() <= 1 for o in out)
    assert any(np.allclose(o[:, 0], o[:, 1]) for o in out)  # some views grey


def test_bench_grasp_sources_and_reuse_of_finished_runs(tmp_path):
    from siam.bench import BenchConfig, _finished_run, grasp_sources
    from siam.errors import UnknownNameError
    from siam.outputs import write_config, write_json

    assert grasp_sources("learned, oracle") == ["learned", "oracle"]
    for bad in ("", "learned,learned", "magic"):
        with pytest.raises(UnknownNameError, match="grasp"):
            grasp_sources(bad)
    sub = tmp_path / "heuristic"
    sub.mkdir()
    done = BenchConfig(out=sub, grasp="heuristic", per_category=5)
    write_config(sub, done, None)
    write_json(sub / "summary.json", {"prior_weights_sha256": None, "n_objects": 50})
    assert _finished_run(replace(done, reuse_runs=True))["n_objects"] == 50
    with pytest.raises(InvalidInputError, match="per_category"):
        _finished_run(replace(done, per_category=2))
    write_json(sub / "summary.json", {"prior_weights_sha256": "0" * 64})
    with pytest.raises(InvalidInputError, match="interaction-prior weights"):
        _finished_run(replace(done, grasp="learned"))


def test_the_bench_simulates_with_its_survey_and_averaging_settings(tmp_path):
    """``siam bench --survey --other-views-m 0.03`` reaches every object's simulation; by default
    neither is on, as in ``siam simulate``."""
    from siam.bench import BenchConfig, _Job, simulate_config

    job = _Job("door", 1000003, "door_1000003", {"category": "door"})
    sim = simulate_config(BenchConfig(out=tmp_path, survey=True, other_views_m=0.03), tmp_path / "c", job)
    assert sim.interaction.survey and sim.propose.other_views_m == 0.03
    assert sim.seed == 1000003 and sim.category == "door" and sim.grasp == "learned"
    sim = simulate_config(BenchConfig(out=tmp_path), tmp_path / "c", job)
    default = SimulateConfig(out=tmp_path / "c")
    assert sim.interaction == default.interaction and sim.propose == default.propose


def test_the_robot_decides_on_the_depth_its_capture_holds(tmp_path):
    """The simulated robot proposes on its frame as the capture stores it (millimetre depth), so
    `siam propose` on the written capture gives the grasp the robot executed from that frame
    (sub-millimetre depth moved which points a 2,048-point sample kept, and with it the choice)."""
    r = simulate(SimulateConfig(out=tmp_path / "cap", category="dishwasher", seed=2, views=0, width=320, height=240))
    doc = json.loads((r.capture_dir / "capture.json").read_text())
    first = doc["attempts"][0]
    assert first["grasp_source"] == "learned" and not first.get("earlier_view", False)
    pre = read_capture(r.capture_dir).pre
    (best, *_) = propose_on_frame(Proposer("learned"), pre, CloudConfig(), np.random.default_rng(0))
    np.testing.assert_allclose(best.point, first["grasp_point"], atol=1e-9)


def _prior_views_with_a_share(tmp_path, first_object: int, per_object: int, share: str):
    """Two real-size prior views from ``first_object`` on, without and with ``share`` at 1: (the
    plain config, its views, the shared dataset's folder, its views)."""
    from siam.generate import GenerateConfig, generate_pairs

    plain = GenerateConfig(out=tmp_path / "plain", split="prior", n=2, pairs_per_object=per_object, width=320,
                           height=240, size="real", first_object=first_object, workers=0)
    a = np.load(generate_pairs(plain) / "views.npz")
    folder = generate_pairs(replace(plain, out=tmp_path / share, **{share: 1.0}))
    return plain, a, folder, np.load(folder / "views.npz")


def test_prior_views_of_tall_storage(tmp_path):
    """--tall-share 1: the real-size cabinet (object 4) is a tall unit, which the view's cloud
    shows (over 1.5 m tall); the recipe names the flag; the other categories are the objects
    they were (the laptop's view unchanged); pairs refuse it."""
    from siam.generate import generate_pairs
    from siam.outputs import generate_flags

    plain, a, tall, b = _prior_views_with_a_share(tmp_path, 3, 1, "tall_share")
    assert list(a["category"]) == list(b["category"]) == ["laptop", "storage"]
    np.testing.assert_array_equal(a["points"][0], b["points"][0])
    heights = [float(np.ptp(p[:, 2])) for p in (a["points"][1], b["points"][1])]
    assert heights[0] < 1.0 < 1.5 < heights[1]
    assert generate_flags(json.loads((tall / "config.json").read_text())["config"]) == "--size real --tall-share 1.0 --first-object 3"
    with pytest.raises(InvalidInputError, match="--tall-share: only for --split prior"):
        generate_pairs(replace(plain, out=tmp_path / "pairs", split="train", tall_share=0.5))


def test_prior_views_of_objects_built_into_a_wall(tmp_path):
    """--built-in-share 1: the real-size dishwasher (object 2) stands in a plain wall, which widens
    the view's cloud; the recipe names the flag; pairs refuse it."""
    from siam.generate import generate_pairs
    from siam.outputs import generate_flags

    plain, a, built, b = _prior_views_with_a_share(tmp_path, 2, 2, "built_in_share")
    assert list(a["category"]) == list(b["category"]) == ["dishwasher", "dishwasher"]
    width = [max(float(np.ptp(p[:, 0])), float(np.ptp(p[:, 1]))) for p in (a["points"][0], b["points"][0])]
    assert width[1] > width[0] + 0.1  # the wall beside it (10-60 cm each side)
    assert generate_flags(json.loads((built / "config.json").read_text())["config"]) == "--size real --built-in-share 1.0 --first-object 2"
    with pytest.raises(InvalidInputError, match="only for --split prior"):
        generate_pairs(replace(plain, out=tmp_path / "pairs", split="train", built_in_share=0.5))
