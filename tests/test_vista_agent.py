"""The ``vista`` policy: the closed loop, its ablations, its trace and its options, played in the
ray-cast box world of the CoW tests (tiny imagination model, randomly initialised filter)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from vista_mani.agents.api import PolicyOptionError  # noqa: E402
from vista_mani.agents.registry import policy_is_privileged  # noqa: E402
from vista_mani.agents.vista import ais  # noqa: E402
from vista_mani.agents.vista.agent import VistaPolicy, direction_peak  # noqa: E402
from vista_mani.agents.vista.imagination import diffusion  # noqa: E402
from vista_mani.agents.vista.models import paf  # noqa: E402
from vista_mani.agents.vista.perception import describe_attention, verified_evidence  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("vista_models")
    torch.manual_seed(0)
    cfg = diffusion.DiffusionConfig(
        image_size=16, block_out_channels=(16, 32), attention_head_dim=8
    )
    diffusion.save_weights(d / "diff.pt", diffusion.build_unet(cfg), cfg, {})
    paf.save_weights(d / "paf.pt", paf.PerceptualAlignmentFilter(), 0.5, {})
    return {"paf_weights": str(d / "paf.pt"), "imagination_path": str(d / "diff.pt")}


WORLD = dict(
    room=(-1.0, -1.5, 4.0, 1.5),
    boxes=((1.5, -1.5, 0.0, 1.7, 0.2, 1.2), (3.0, 0.6, 0.0, 3.2, 0.8, 0.5)),
    target=1,
)


@pytest.fixture
def play(models, box_world, run_episode):
    """``play(steps=30, **options) -> (policy, actions)``: one episode in the box world."""

    def _play(steps: int = 30, **opts):
        p = VistaPolicy(**models, inpaint_every=3, **opts)
        actions, _, _ = run_episode(p, box_world.BoxWorld(**WORLD), max_steps=steps)
        return p, actions

    return _play


def test_closed_loop_writes_a_readable_trace(play):
    p, actions = play()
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
    _, again = play()
    assert again == actions


def test_ablations(play):
    p, _ = play(steps=20, imagination=False)
    assert {r["mode"] for r in p.episode_trace()} == {"none"}
    assert all("inpaint" not in r["latency_ms"] for r in p.episode_trace())
    p, _ = play(steps=20, ais=False)
    assert {r["mode"] for r in p.episode_trace()} == {"dynamic"}
    p, _ = play(steps=20, filter=False, imagination=False)
    assert all("filter" not in r["latency_ms"] for r in p.episode_trace())
    p, _ = play(steps=20, cot=False)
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


def test_video_overlay_composes(play):
    from vista_mani.eval.video import compose_frame

    p, _ = play(steps=15)
    panels, lines = p.video_overlay()
    assert [n for n, _ in panels] == ["I_SD", "I_inpaint", "A_t"]
    assert lines[0].startswith("mode ") and lines[1].startswith("caption: ")
    view = np.zeros((112, 112, 3), np.uint8)
    frame = compose_frame(view, None, "ep step 1: MoveAhead", panels, lines)
    assert frame.shape[1] >= 112 + 4 + 112 // 3 and frame.shape[0] >= 112 + 18 * (1 + len(lines))


def test_scheduler_picks_static_only_when_sure_and_similar():
    assert ais.choose_mode(0.1, 0.9, 0.5, 0.5) == "static"
    assert ais.choose_mode(0.6, 0.9, 0.5, 0.5) == "dynamic"
    assert ais.choose_mode(0.1, 0.4, 0.5, 0.5) == "dynamic"
    assert ais.choose_mode(0.1, 0.9, 0.5, 0.5, adaptive=False) == "dynamic"
    assert ais.choose_mode(0.1, 0.9, 0.5, 0.5, imagination=False) == "none"
    s = ais.ImaginationScheduler(0.5, 0.5)
    assert s.update((0.0, 0.0), 0) == "dynamic"  # the first step: entropy 1, so u = 0.5
    s.entropy, s.similarity = 0.0, 0.9
    assert s.update((0.25, 0.0), 0) == "static"
    assert s.uncertainty == 0.0 and s.previous_mode == "dynamic"
    s.reset()
    assert s.positions == [] and s.mode == "dynamic" and s.uncertainty == 1.0


def test_trajectory_deviation_counts_revisits_and_blocked_moves():
    line = [(0.5 * i, 0.0) for i in range(20)]  # each pose 0.5 m from the next
    assert ais.trajectory_deviation(line, 0) == 0.0
    assert ais.trajectory_deviation([(0.0, 0.0), (0.25, 0.0)] * 10, 0) == 1.0  # back and forth
    assert ais.trajectory_deviation(line[:5], 1) == pytest.approx(1 / 3)
    assert ais.trajectory_deviation(line[:5], 5) == 1.0
    assert ais.trajectory_uncertainty(0.4, 0.2) == pytest.approx(0.3)


def test_dynamic_imagination_refreshes_on_schedule():
    assert ais.refresh_due("static", "static", 5, 8, have_view=False)  # nothing drawn yet
    assert not ais.refresh_due("static", "dynamic", 8, 8, have_view=True)
    assert ais.refresh_due("dynamic", "dynamic", 16, 8, have_view=True)
    assert not ais.refresh_due("dynamic", "dynamic", 17, 8, have_view=True)
    assert ais.refresh_due("dynamic", "static", 17, 8, have_view=True)  # switched to dynamic


def test_thresholds_come_from_options_then_calibration(monkeypatch):
    assert ais.resolve_thresholds(0.2, 0.7) == (0.2, 0.7)
    monkeypatch.setattr(ais, "load_thresholds", lambda: {"tau_u": 0.3})
    assert ais.resolve_thresholds(None, None) == (0.3, ais.DEFAULT_TAU)
    assert ais.resolve_thresholds(None, 0.6) == (0.3, 0.6)


def test_evidence_counts_half_where_the_filter_does_not_support_it():
    evidence = np.full((20, 20), 0.8, np.float32)
    attention = np.zeros((20, 20), np.float32)
    attention[10, 10] = 1.0
    out = verified_evidence(evidence, attention, 0.5)
    assert out.dtype == np.float32
    assert out[10, 10] == out[10, 18] == pytest.approx(0.8)  # within the dilated support
    assert out[0, 0] == out[19, 19] == pytest.approx(0.4)
