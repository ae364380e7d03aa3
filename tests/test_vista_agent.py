"""The ``vista`` policy: the closed loop, its ablations, its trace and its options, played in the
ray-cast box world of the CoW tests (tiny imagination model, randomly initialised filter)."""

from __future__ import annotations

import numpy as np
import pytest
from test_cow import run_episode
from test_mapping import BoxWorld

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from vista_mani.agents.api import PolicyOptionError  # noqa: E402
from vista_mani.agents.registry import policy_is_privileged  # noqa: E402
from vista_mani.agents.vista.agent import (  # noqa: E402
    VistaPolicy,
    describe_attention,
    direction_peak,
)
from vista_mani.agents.vista.imagination import diffusion as D  # noqa: E402
from vista_mani.agents.vista.models import paf as P  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("vista_models")
    torch.manual_seed(0)
    cfg = D.DiffusionConfig(image_size=16, block_out_channels=(16, 32), attention_head_dim=8)
    D.save_weights(d / "diff.pt", D.build_unet(cfg), cfg, {})
    P.save_weights(d / "paf.pt", P.PerceptualAlignmentFilter(), 0.5, {})
    return {"paf_weights": str(d / "paf.pt"), "imagination_path": str(d / "diff.pt")}


WORLD = dict(
    room=(-1.0, -1.5, 4.0, 1.5),
    boxes=((1.5, -1.5, 0.0, 1.7, 0.2, 1.2), (3.0, 0.6, 0.0, 3.2, 0.8, 0.5)),
    target=1,
)


def play(models, steps: int = 30, **opts):
    p = VistaPolicy(**models, inpaint_every=3, **opts)
    actions, _, _ = run_episode(p, BoxWorld(**WORLD), max_steps=steps)
    return p, actions


def test_closed_loop_writes_a_readable_trace(models):
    p, actions = play(models)
    tr = p.episode_trace()
    assert len(tr) == len(actions)
    assert {r["mode"] for r in tr} <= {"static", "dynamic"}
    assert all(0.0 <= r["u"] <= 1.0 and -1.0 <= r["s"] <= 1.0 for r in tr)
    assert all(r["caption"].endswith("mug") for r in tr)
    assert all({"localizer", "filter", "total"} <= set(r["latency_ms"]) for r in tr)
    assert "inpaint" in tr[0]["latency_ms"] and "imagine" in tr[0]["latency_ms"]
    explored = [r for r in tr if r["reasoning"]]
    assert explored, "the reasoner was never asked (no exploration step)"
    r = explored[0]
    assert "Goal grounding:" in r["reasoning"] and "Decision justification:" in r["reasoning"]
    assert r["choice"] in r["probs"] and abs(sum(r["probs"].values()) - 1) < 1e-3
    # deterministic: the same episode again gives the same actions
    _, again = play(models)
    assert again == actions


def test_ablations(models):
    p, _ = play(models, steps=20, imagination=False)
    assert {r["mode"] for r in p.episode_trace()} == {"none"}
    assert all("inpaint" not in r["latency_ms"] for r in p.episode_trace())
    p, _ = play(models, steps=20, ais=False)
    assert {r["mode"] for r in p.episode_trace()} == {"dynamic"}
    p, _ = play(models, steps=20, filter=False, imagination=False)
    assert all("filter" not in r["latency_ms"] for r in p.episode_trace())
    p, _ = play(models, steps=20, cot=False)
    texts = [r["reasoning"] for r in p.episode_trace() if r["reasoning"]]
    assert texts and all(t.startswith("Answer:") for t in texts)


def test_options_and_privilege(models):
    assert policy_is_privileged("vista", {}) is False
    with pytest.raises(PolicyOptionError, match="reasoner_path"):
        VistaPolicy(**models, reasoner="hf")
    with pytest.raises(PolicyOptionError, match="reasoner_url"):
        VistaPolicy(**models, reasoner="openai")
    with pytest.raises(PolicyOptionError, match="unknown reasoner"):
        VistaPolicy(**models, reasoner="oracle")


def test_attention_helpers():
    a = np.zeros((100, 100), np.float32)
    a[40:60, :20] = 1.0
    assert "left side" in describe_attention(a, 0.5)
    assert "nothing" in describe_attention(np.zeros((10, 10)), 0.5)
    assert direction_peak(a, 40.0) == 1.0 and direction_peak(a, 0.0) == 0.0
    a[50, 95] = 0.3  # one weak response at the right edge: the peak, not a diluted mean
    assert direction_peak(a, -40.0) == pytest.approx(0.3)
    assert direction_peak(a, 120.0) == 0.0


def test_video_overlay_composes(models):
    from vista_mani.eval.video import compose_frame

    p, _ = play(models, steps=15)
    panels, lines = p.video_overlay()
    assert [n for n, _ in panels] == ["I_SD", "I_inpaint", "A_t"]
    assert lines[0].startswith("mode ") and lines[1].startswith("caption: ")
    view = np.zeros((112, 112, 3), np.uint8)
    frame = compose_frame(view, None, "ep step 1: MoveAhead", panels, lines)
    assert frame.shape[1] >= 112 + 4 + 112 // 3 and frame.shape[0] >= 112 + 18 * (1 + len(lines))
