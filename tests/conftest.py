"""Shared fixtures: small, seeded, fast."""

import pytest

import siam  # noqa: F401  (selects the GL backend before MuJoCo is imported)
from siam.pipeline import SimulateConfig, simulate


@pytest.fixture(scope="session")
def small_capture(tmp_path_factory):
    """One reduced simulated interaction (drawer of the demo cabinet, tabletop size: at 160x120 a
    full-size cabinet seen whole has too few pixels for the self-check), shared by several tests."""
    out = tmp_path_factory.mktemp("sim") / "capture"
    result = simulate(SimulateConfig(out=out, category="storage", seed=3, part="drawer_1_0", grasp="oracle", views=2,
                                     width=160, height=120, storage_layout=[["door"], ["drawer"]],
                                     size="tabletop"))
    return result


@pytest.fixture(scope="session")
def small_model(small_capture, tmp_path_factory):
    """The full model of the shared small capture (``siam model`` with figures), made once.
    Tests read it; a test that changes files copies it first."""
    from siam.cli import main

    out = tmp_path_factory.mktemp("model") / "model"
    assert main(["model", str(small_capture.capture_dir), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def small_gt_segmentation(small_capture, tmp_path_factory):
    """The model of the shared small capture with the true part masks (stage isolation)."""
    from siam.pipeline import ModelConfig, model

    out = tmp_path_factory.mktemp("model_gt_segmentation") / "model"
    return model(ModelConfig(capture=small_capture.capture_dir, out=out, gt_segmentation=True, figures=False))
