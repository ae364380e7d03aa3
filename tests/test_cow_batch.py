"""CoW's batched path (``eval --batch-size N``): the slots share one localizer model and its
forward pass runs once over all their frames, with the decisions of the one-by-one path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vista_mani.agents.api import ACTION_NAMES, TaskSpec
from vista_mani.agents.localizers.semantic import SemanticLocalizer
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.envs.presets import PRESETS


def _task(category: str, i: int) -> TaskSpec:
    return TaskSpec(
        "objectnav", category, None, PRESETS["cow"].to_dict(), f"ep{i}", ACTION_NAMES, i
    )


def _frames(n: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{"rgb": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8)} for _ in range(n)]


class _Counting(torch.nn.Module):
    """Wraps a model, counting forward calls and the frames they carried."""

    def __init__(self, model):
        super().__init__()
        self.inner, self.calls, self.frames = model, 0, 0
        self.config = model.config

    def forward(self, x):
        self.calls += 1
        self.frames += int(x.shape[0])
        return self.inner(x)


def test_localizers_share_one_model_and_prefetch_runs_one_pass():
    a, b, c = SemanticLocalizer(), SemanticLocalizer(), SemanticLocalizer()
    assert a.model is b.model is c.model  # loaded once per process
    counting = _Counting(a.model)
    for loc, goal in zip((a, b, c), ("Mug", "Apple", "Vase"), strict=True):
        loc.model = counting
        loc.reset(goal, _task(goal, 0))
    frames = _frames(3)
    SemanticLocalizer.prefetch([a, b, c], frames)
    assert (counting.calls, counting.frames) == (1, 3)
    batched = [loc.relevance(f) for loc, f in zip((a, b, c), frames, strict=True)]
    assert counting.calls == 1  # relevance() used the prefetched probabilities
    for loc in (a, b, c):
        loc._cache = None
    single = [loc.relevance(f) for loc, f in zip((a, b, c), frames, strict=True)]
    assert counting.calls == 4
    for x, y in zip(batched, single, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-5)


def test_cow_act_batch_decides_as_act_with_one_forward_per_round():
    goals = ("Mug", "Apple")
    solo = [CowPolicy(localizer="learned") for _ in goals]
    batch = [CowPolicy(localizer="learned") for _ in goals]
    counting = _Counting(batch[0].localizer.model)
    for i, g in enumerate(goals):
        solo[i].reset(_task(g, i))
        batch[i].reset(_task(g, i))
        batch[i].localizer.model = counting
    rng = np.random.default_rng(1)
    K = np.array([[112.0, 0, 112], [0, 112.0, 112], [0, 0, 1]], np.float32)
    for t in range(4):
        obs = [
            {
                "rgb": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
                "depth": rng.uniform(0.5, 4.0, (224, 224)).astype(np.float32),
                "intrinsics": K,
                "camera_pose": np.eye(4, dtype=np.float32),
                "horizon": 0.0,
            }
            for _ in goals
        ]
        want = [p.act(o) for p, o in zip(solo, obs, strict=True)]
        assert CowPolicy.act_batch(batch, obs) == want
        assert counting.calls == t + 1 and counting.frames == 2 * (t + 1)


@pytest.mark.render
@pytest.mark.slow
def test_real_env_cow_learned_batched_records_equal_unbatched(tmp_path):
    """VistaObjectNav-v1, 3 mini episodes, CoW + learned localizer: --batch-size 3 == 1."""
    from vista_mani.eval.run import EvalConfig, evaluate

    def run(b):
        cfg = EvalConfig(
            out=tmp_path / f"b{b}",
            split="mini",
            agent="cow",
            agent_options={"localizer": "learned"},
            episodes=3,
            workers=0,
            batch_size=b,
            progress=False,
            width=96,
            height=96,
        )
        recs = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in evaluate(cfg).records]
        return sorted(recs, key=lambda r: r["episode_id"])

    assert run(3) == run(1)
