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
