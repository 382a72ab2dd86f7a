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


@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_category_meshes_are_watertight_and_urdf_loads(category, tmp_path):
    for seed in SEEDS:
        asset = generate(category, seed)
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
        assert np.linalg.norm(hi - lo) <= MAX_DIAGONAL_M + 1e-9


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


def test_storage_part_counts_span_one_to_six():
    counts = {len(generate("storage", s).joints) for s in range(40)}
    assert min(counts) >= 1 and max(counts) <= 6 and len(counts) >= 4


def test_unknown_category_lists_valid_ones():
    with pytest.raises(UnknownNameError) as exc:
        generate("sofa", 0)
    assert "'sofa'" in str(exc.value) and "laptop" in str(exc.value)
