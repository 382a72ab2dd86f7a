"""Shared fixtures: small, seeded, fast."""

import pytest

import siam  # noqa: F401  (selects the GL backend before MuJoCo is imported)
from siam.pipeline import SimulateConfig, simulate


@pytest.fixture(scope="session")
def small_capture(tmp_path_factory):
    """One reduced simulated interaction (drawer of the demo cabinet), shared by several tests."""
    out = tmp_path_factory.mktemp("sim") / "capture"
    result = simulate(SimulateConfig(out=out, category="storage", seed=3, part="drawer_1_0", views=2,
                                     width=160, height=120, storage_layout=[["door"], ["drawer"]]))
    return result
