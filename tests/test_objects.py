import mujoco
import numpy as np
import pytest
import yourdfpy

from siam.errors import InvalidInputError, UnknownNameError
from siam.objects import CATEGORIES, generate
from siam.objects.asset import link_meshes, write_urdf
from siam.objects.registry import MAX_DIAGONAL_M
from siam.types import JointType

SEEDS = (0, 1, 2)


@pytest.mark.parametrize("size", ["real", "tabletop"])
@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_category_meshes_are_watertight_and_urdf_loads(category, size, tmp_path):
    for seed in SEEDS:
        asset = generate(category, seed, size=size)
        assert asset.joints, f"{category} {seed} has no joint"
        for link in asset.links:
            for mesh, _ in link_meshes(link):
                assert mesh.is_watertight and mesh.is_winding_consistent, (category, seed, link.name)
                assert mesh.volume > 0
        movable = {j.child for j in asset.joints}
        assert any(asset.link(c).handles for c in movable), "an actionable part needs a handle"
        folder = tmp_path / f"{category}_{seed}"
        urdf_path = write_urdf(asset, folder)
        urdf = yourdfpy.URDF.load(str(urdf_path))
        assert {j.name for j in urdf.robot.joints} == {j.name for j in asset.joints}
        from lxml import etree

        filenames = [m.get("filename") for m in etree.parse(str(urdf_path)).iter("mesh")]
        assert filenames and all(f.startswith("meshes/") and (folder / f).is_file() for f in filenames)
        model = mujoco.MjModel.from_xml_path(str(urdf_path))
        assert model.njnt == len(asset.joints)
        lo, hi = asset.extent
        if size == "tabletop":
            assert np.linalg.norm(hi - lo) <= MAX_DIAGONAL_M + 1e-9


REAL_HEIGHTS = {"refrigerator": (1.5, 2.25), "dishwasher": (0.82, 1.15), "oven": (0.82, 1.2), "door": (1.9, 2.5),
                "table": (0.7, 0.78), "storage": (0.7, 2.25)}


@pytest.mark.parametrize("category", sorted(REAL_HEIGHTS))
def test_real_size_objects_have_real_dimensions(category):
    """Full-size furniture and appliances stand as tall as real ones (a wall behind adds 0.2 m)."""
    lo_h, hi_h = REAL_HEIGHTS[category]
    for seed in range(8):
        lo, hi = generate(category, seed).extent
        assert lo_h - 1e-9 <= hi[2] - lo[2] <= hi_h, (category, seed, hi - lo)
        assert lo[2] >= -1e-9


def test_real_storage_spans_widths_fronts_and_mountings():
    assets = [generate("storage", s) for s in range(40)]
    widths = [a.extent[1, 1] - a.extent[0, 1] for a in assets]
    fronts = [len(a.joints) for a in assets]
    lowest_front = [min(np.asarray(j.origin)[2] for j in a.joints) for a in assets]
    assert min(widths) < 0.8 and max(widths) > 1.5
    assert max(fronts) <= 8 and max(fronts) >= 6
    assert any(z > 1.3 for z in lowest_front), "some cabinets hang on a wall"
    handles = [link.pieces[-1].cut for a in assets for link in a.links[1:]]
    assert any(handles), "some fronts have a recessed grip"


def test_real_fronts_without_handles_still_say_where_to_grip():
    """Edge grips add no piece but still annotate the graspable spot, near the front's free edge."""
    seen = 0
    for seed in range(40):
        asset = generate("storage", seed)
        for j in asset.joints:
            link = asset.link(j.child)
            assert link.handles, (seed, link.name)
            if len(link.pieces) in (1, 5):  # a door panel or a drawer (front and tray) with nothing added
                seen += 1
    assert seen > 0


@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_same_seed_same_object_and_seeds_differ(category):
    a, b, c = generate(category, 5), generate(category, 5), generate(category, 6)

    def signature(asset):
        return [(p.kind, p.size, p.T_object_piece.tobytes(), p.rgba) for l in asset.links for p in l.pieces]

    assert signature(a) == signature(b)
    assert signature(a) != signature(c)


@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_positive_joint_motion_opens_the_part(category):
    """Moving a joint towards its upper limit takes the handle away from the object's body."""
    for seed in SEEDS:
        asset = generate(category, seed)
        lo, hi = asset.extent
        centre = (lo + hi) / 2
        for j in asset.joints:
            handles = asset.link(j.child).handles
            if not handles:
                continue
            h = np.asarray(handles[0].point)
            step = 0.2 * (j.upper - j.lower)
            if j.type is JointType.REVOLUTE:
                import trimesh

                R = trimesh.transformations.rotation_matrix(step, j.axis, j.origin)
                moved = (R @ np.append(h, 1.0))[:3]
            else:
                moved = h + step * np.asarray(j.axis)
            assert np.linalg.norm(moved - centre) > np.linalg.norm(h - centre), (category, seed, j.name)


def test_storage_layout_is_honoured_and_checked():
    asset = generate("storage", 0, layout=[["door", "door"], ["drawer"]])
    kinds = sorted(j.type.value for j in asset.joints)
    assert kinds == ["prismatic", "revolute", "revolute"]
    with pytest.raises(InvalidInputError, match="shelf"):
        generate("storage", 0, layout=[["shelf"]])


def test_tabletop_storage_part_counts_span_one_to_six():
    counts = {len(generate("storage", s, size="tabletop").joints) for s in range(40)}
    assert min(counts) >= 1 and max(counts) <= 6 and len(counts) >= 4


def test_unknown_category_lists_valid_ones():
    with pytest.raises(UnknownNameError) as exc:
        generate("sofa", 0)
    assert "'sofa'" in str(exc.value) and "laptop" in str(exc.value)


@pytest.mark.parametrize("category", ["storage", "dishwasher"])
def test_a_worktop_is_one_static_slab_over_the_object_the_seed_gives(category, tmp_path):
    from siam.objects.furniture import WORKTOP_COLOURS

    for seed in SEEDS:
        plain, topped = generate(category, seed), generate(category, seed, worktop_seed=seed + 7)
        assert [(j.name, j.origin.tolist(), j.axis.tolist()) for j in plain.joints] == \
            [(j.name, j.origin.tolist(), j.axis.tolist()) for j in topped.joints]
        assert [len(link.pieces) for link in plain.links[1:]] == [len(link.pieces) for link in topped.links[1:]]
        added = [p for p in topped.links[0].pieces if p.rgba in WORKTOP_COLOURS and p.kind == "box"]
        if len(topped.links[0].pieces) == len(plain.links[0].pieces):  # a wall cabinet carries none
            assert category == "storage" and not added
            continue
        assert len(topped.links[0].pieces) == len(plain.links[0].pieces) + 1 and len(added) >= 1
        slab = added[-1].mesh().bounds
        assert 0.02 <= slab[1, 2] - slab[0, 2] <= 0.04
        parts_top = max(p.mesh().bounds[1, 2] for link in topped.links[1:] for p in link.pieces)
        assert slab[0, 2] >= parts_top - 1e-9  # the fronts open beneath it
    assert yourdfpy.URDF.load(str(write_urdf(topped, tmp_path / category))) is not None


def test_a_tall_storage_unit_has_full_height_doors_and_the_seed_s_colours(tmp_path):
    """tall_seed: a 1.8-2.2 m unit whose tallest door spans most of it, hinged on a vertical
    edge, in the body colour the plain cabinet of that seed has; only for a real-size cabinet."""
    for seed in SEEDS:
        plain, tall = generate("storage", seed), generate("storage", seed, tall_seed=seed + 5)
        lo, hi = tall.extent
        assert 1.8 - 1e-6 <= hi[2] - lo[2] <= 2.2 + 0.3  # a wall behind reaches 0.2 m above
        doors = [link for link in tall.links[1:] if link.name.startswith("door")]
        span = max(link.pieces[0].mesh().bounds[1, 2] - link.pieces[0].mesh().bounds[0, 2] for link in doors)
        assert span > 0.55 * (hi[2] - lo[2])
        assert all(abs(j.axis[2]) == 1.0 for j in tall.joints if j.name.startswith("door"))
        assert plain.links[0].pieces[0].rgba == tall.links[0].pieces[0].rgba
    assert yourdfpy.URDF.load(str(write_urdf(tall, tmp_path / "tall"))) is not None
    with pytest.raises(InvalidInputError, match="tall_seed"):
        generate("storage", 0, size="tabletop", tall_seed=1)


@pytest.mark.parametrize("category", ["safe", "dishwasher", "storage"])
def test_a_built_in_object_is_its_seed_s_object_in_a_plain_wall_flush_with_its_front(category, tmp_path):
    """The joints and the moving parts are those the seed gives; the wall's panels are static
    pieces of the base whose faces lie within 2 cm of the carcass front, clear of every moving
    part's outline (no panel overlaps the fronts seen from ahead), and around it on both sides."""
    for seed in SEEDS:
        plain = CATEGORIES[category](np.random.default_rng(seed), size="real")  # where it stands not drawn
        built = generate(category, seed, built_in_seed=seed + 11)
        assert [(j.name, j.origin.tolist(), j.axis.tolist()) for j in plain.joints] == \
            [(j.name, j.origin.tolist(), j.axis.tolist()) for j in built.joints]
        assert [[p.size for p in link.pieces] for link in plain.links[1:]] == \
            [[p.size for p in link.pieces] for link in built.links[1:]]
        n = len(plain.links[0].pieces)
        assert [(p.size, p.T_object_piece.tolist()) for p in built.links[0].pieces[:n]] == \
            [(p.size, p.T_object_piece.tolist()) for p in plain.links[0].pieces]
        panels = [p.mesh().bounds for p in built.links[0].pieces[n:]]
        front = max(p.mesh().bounds[1, 0] for p in plain.links[0].pieces)
        assert 3 <= len(panels) <= 4 and all(-0.02 <= b[1, 0] - front <= 0.01 for b in panels)
        moving = np.array([p.mesh().bounds for link in built.links[1:] for p in link.pieces if not p.cut])
        lo, hi = moving[:, 0].min(axis=0), moving[:, 1].max(axis=0)
        for b in panels:  # seen from ahead (the y-z plane), no panel covers a moving part
            assert b[1, 1] <= lo[1] or b[0, 1] >= hi[1] or b[1, 2] <= lo[2] or b[0, 2] >= hi[2]
        assert min(b[0, 1] for b in panels) < lo[1] - 0.09 and max(b[1, 1] for b in panels) > hi[1] + 0.09
    assert yourdfpy.URDF.load(str(write_urdf(built, tmp_path / category))) is not None
    with pytest.raises(InvalidInputError, match="only real-size objects"):
        generate(category, 0, size="tabletop", built_in_seed=1)
