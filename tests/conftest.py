"""Shared test fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def one_torch_thread():
    """Tiny models run far faster single-threaded than fighting busy cores for intra-op threads.
    Use with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    torch = pytest.importorskip("torch")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def vista_models(tmp_path_factory):
    """VISTA's option paths (``paf_weights``, ``imagination_path``) to a tiny diffusion imaginer
    and an untrained filter, built from seed 0 without touching the global torch generator."""
    pytest.importorskip("diffusers")
    torch = pytest.importorskip("torch")
    from vista_mani.agents.vista.imagination import diffusion
    from vista_mani.agents.vista.models import paf

    d = tmp_path_factory.mktemp("vista_models")
    with torch.random.fork_rng():
        torch.manual_seed(0)
        cfg = diffusion.DiffusionConfig(
            image_size=16, block_out_channels=(16, 32), attention_head_dim=8
        )
        diffusion.save_weights(d / "diff.pt", diffusion.build_unet(cfg), cfg, {})
        paf.save_weights(d / "paf.pt", paf.PerceptualAlignmentFilter(), 0.5, {})
    return {"paf_weights": str(d / "paf.pt"), "imagination_path": str(d / "diff.pt")}


@pytest.fixture
def fake_nav():
    """The evaluation runner's test bench (tests/fake_nav.py): a corridor env registered as
    ``fake_nav:FakeNav-v0``, its episode sets, an EvalConfig factory and test policies."""
    import fake_nav

    return fake_nav


@pytest.fixture
def box_world():
    """The agent tests' ray-cast room (tests/box_world.py): ``BoxWorld``, the camera helpers, the
    CoW ``task`` and ``run_episode``."""
    import box_world

    return box_world


@pytest.fixture
def run_episode(box_world):
    """``run_episode(policy, world, start=..., max_steps=150, seed=7) -> (actions, pose, horizon)``."""
    return box_world.run_episode
