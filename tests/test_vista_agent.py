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
from vista_mani.agents.vista.agent import VistaPolicy  # noqa: E402
from vista_mani.agents.vista.models import paf  # noqa: E402
from vista_mani.agents.vista.perception import describe_attention, direction_peak  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def models(vista_models):
    return vista_models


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
    for r in tr:  # static: the final goal's caption; dynamic: the immediate goal's
        if r["mode"] == "static":
            assert r["caption"].endswith("mug")
        else:
            assert r["immediate"] and r["caption"].endswith(f"with a {r['immediate']}")
    assert all({"localizer", "filter", "memory", "total"} <= set(r["latency_ms"]) for r in tr)
    assert "inpaint" in tr[0]["latency_ms"] and "imagine" in tr[0]["latency_ms"]
    explored = [r for r in tr if r["choice"]]
    assert explored, "the reasoner was never asked (no exploration step)"
    r = explored[0]
    assert "Goal grounding:" in r["reasoning"] and "Decision justification:" in r["reasoning"]
    assert r["choice"] in r["probs"] and abs(sum(r["probs"].values()) - 1) < 1e-3
    assert any(d["decision"] == "explore" for d in r["decisions"])
    # deterministic: the same episode again gives the same actions
    _, again = play()
    assert again == actions


def _signature(p, actions) -> tuple:
    tr = p.episode_trace()
    return (tuple(actions), tuple(r["caption"] for r in tr), tuple(r["attention"] for r in tr))


def test_imagination_is_reused_across_episodes_without_changing_them(
    models, box_world, run_episode
):
    """A worker's policy keeps I_SD per caption across episodes: the second episode draws no
    image and decides exactly as a fresh policy does."""
    world = box_world.BoxWorld(**WORLD)

    def episode(p):
        actions, _, _ = run_episode(p, world, max_steps=20)
        tr = p.episode_trace()
        return (
            actions,
            [(r["mode"], r["caption"], r["attention"]) for r in tr],
            sum(r["latency_ms"].get("imagine", 0.0) for r in tr),
        )

    p = VistaPolicy(**models, inpaint_every=3)
    a1, t1, drawn1 = episode(p)
    a2, t2, drawn2 = episode(p)
    a3, t3, _ = episode(VistaPolicy(**models, inpaint_every=3))
    assert a1 == a2 == a3 and t1 == t2 == t3
    assert drawn1 > 0 and drawn2 == 0


def test_each_ablation_changes_captions_attention_or_actions(play):
    # thresholds that let the scheduler choose static (so that ais=false has something to remove)
    full_p, full_a = play(steps=25, tau_u=0.99, tau_s=-1.0)
    full = _signature(full_p, full_a)
    assert "static" in {r["mode"] for r in full_p.episode_trace()}
    p, a = play(steps=25, imagination=False, tau_u=0.99, tau_s=-1.0)
    assert {r["mode"] for r in p.episode_trace()} == {"none"}
    assert all("inpaint" not in r["latency_ms"] for r in p.episode_trace())
    assert _signature(p, a) != full
    p, a = play(steps=25, ais=False, tau_u=0.99, tau_s=-1.0)
    assert {r["mode"] for r in p.episode_trace()} == {"dynamic"}
    assert _signature(p, a) != full
    p, a = play(steps=25, filter=False, tau_u=0.99, tau_s=-1.0)
    assert all(r["attention"] == "" for r in p.episode_trace()) and p.memory is None
    assert _signature(p, a) != full
    p, _ = play(steps=20, filter=False, imagination=False)
    assert all("filter" not in r["latency_ms"] for r in p.episode_trace())
    p, _ = play(steps=20, cot=False)
    texts = [r["reasoning"] for r in p.episode_trace() if r["reasoning"]]
    assert texts and all(t.startswith("Answer:") for t in texts)


def test_static_mode_persists_while_the_view_stays_similar(play):
    p, _ = play(steps=25, tau_u=0.99, tau_s=-1.0)
    modes = [r["mode"] for r in p.episode_trace()]
    run = best = 0
    for m in modes:
        run = run + 1 if m == "static" else 0
        best = max(best, run)
    assert best >= 5, modes
    p, _ = play(steps=25, tau_u=0.99, tau_s=1.0)  # s_t can never exceed 1: always dynamic
    assert {r["mode"] for r in p.episode_trace()} == {"dynamic"}


def test_the_filter_input_images_change_attention(models):
    p = VistaPolicy(**models)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (112, 112, 3), dtype=np.uint8)
    al = p.alignment
    al.reset()
    a1, _ = al.attend(rgb, (56, 56), "mug", "Mug", "dynamic", True, "a bedroom with a bed")
    al.reset()
    a2, _ = al.attend(rgb, (56, 56), "mug", "Mug", "dynamic", True, "a kitchen with a counter")
    # a randomly initialised filter responds weakly, but it does respond to what it is shown
    assert float(np.abs(a1 - a2).max()) > 1e-6


class _FixedFilter(torch.nn.Module):
    """A stand-in filter whose A_t is one value everywhere: agrees (1) or disagrees (0) with any
    detection."""

    def __init__(self, value: float):
        super().__init__()
        self.value = value
        self.cfg = paf.PAFConfig()

    def encode_goal(self, text):
        return torch.zeros(1, 8)

    def encode_imagined(self, imagined, inpainted):
        return imagined, inpainted

    def embed(self, images):
        return torch.ones(images.shape[0], 4) / 2.0

    def forward(self, view, return_embeddings=False, imagined_features=None, goal=None):
        logit = 10.0 if self.value > 0.5 else -10.0
        logits = torch.full((view.shape[0], 1, 56, 56), logit)
        e = torch.ones(view.shape[0], 4) / 2.0
        return (logits, e, e) if return_embeddings else logits


def _stop_episode(models, box_world, run_episode, filter_value: float | None, **opts):
    # no crop verifier: it would decide instead of the filter (tests/test_crop_verifier.py)
    p = VistaPolicy(**models, filter=filter_value is not None, verifier="none", **opts)
    # a localizer that sees the target perfectly (the test-only mask), so only stage 2 decides
    p.localizer.text.relevance = lambda obs: obs["test_mask"].astype(np.float32)
    if filter_value is not None:
        p.alignment.paf = _FixedFilter(filter_value)
    world = box_world.BoxWorld(
        room=(-1.0, -1.5, 3.0, 1.5), boxes=((1.6, -0.2, 0.0, 1.9, 0.2, 0.6),), target=0
    )
    actions, _, _ = run_episode(p, world, max_steps=150)
    stops = [d for r in p.episode_trace() for d in r["decisions"] if d["decision"] == "stop"]
    return actions, stops


def test_stop_goes_through_stage_two_and_the_filter_can_delay_it(models, box_world, run_episode):
    from vista_mani.envs.actions import STOP as STOP_ACTION

    agree, stops = _stop_episode(models, box_world, run_episode, 1.0)
    assert agree[-1] == STOP_ACTION and stops[-1]["verdicts"]["STOP"] == "accept"
    veto, stops = _stop_episode(models, box_world, run_episode, 0.0)
    verdicts = [d["verdicts"]["STOP"] for d in stops]
    # a disagreeing filter sends the agent to look again twice (another viewpoint each time)
    # before the localizer's repeated close views are accepted (the shipped reject_support 0)
    assert verdicts[:3] == ["closer", "closer", "accept"] and veto[-1] == STOP_ACTION
    assert len(veto) > len(agree)  # the filter's doubt cost steps: it changed the actions
    # without the verification stage (cot=false) the same disagreeing filter cannot veto
    raw, stops = _stop_episode(models, box_world, run_episode, 0.0, cot=False)
    assert raw[-1] == STOP_ACTION and stops[-1]["verdicts"]["STOP"] == "accept"
    # and without a filter the localizer's close look decides alone
    solo, _ = _stop_episode(models, box_world, run_episode, None)
    assert solo[-1] == STOP_ACTION


def test_stage_three_stops_facing_the_goal(models, box_world, run_episode):
    """An accepted instance off-centre is faced (turn, tilt) before Stop; ``cot=false`` stops at
    once, with the goal 30 deg off the image centre."""
    from vista_mani.envs.actions import LOOK_DOWN
    from vista_mani.envs.actions import STOP as STOP_ACTION

    ends = {}
    for cot in (True, False):
        p = VistaPolicy(**models, cot=cot, spin_steps=0, verifier="none")
        p.localizer.text.relevance = lambda obs: obs["test_mask"].astype(np.float32)
        p.alignment.paf = _FixedFilter(1.0)
        world = box_world.BoxWorld(
            room=(-1.0, -1.5, 3.0, 1.5), boxes=((0.5, -0.8, 0.0, 0.7, -0.6, 0.6),), target=0
        )
        actions, pose, horizon = run_episode(p, world, max_steps=60)
        assert actions[-1] == STOP_ACTION
        off = (np.degrees(np.arctan2(-0.7 - pose.y, 0.6 - pose.x)) - pose.yaw + 180) % 360 - 180
        ends[cot] = (actions, abs(off), horizon)
    (with_cot, off_cot, tilt), (raw, off_raw, _) = ends[True], ends[False]
    assert off_cot < 15 < off_raw and tilt > 0 and LOOK_DOWN in with_cot
    assert len(with_cot) > len(raw)  # the extra turn and tilt are stage 3's


def test_a_rejection_level_lets_the_filter_veto_the_stop(models, box_world, run_episode):
    from vista_mani.envs.actions import STOP as STOP_ACTION

    veto, stops = _stop_episode(models, box_world, run_episode, 0.0, reject_support=0.2)
    verdicts = [d["verdicts"]["STOP"] for d in stops]
    # two closer looks, then the filter's 0 agreement (< 0.2) rejects the instance: no Stop there
    assert verdicts[:3] == ["closer", "closer", "reject"]
    assert STOP_ACTION not in veto[: len(veto) - 1] and "accept" not in verdicts[:3]
    # an agreeing filter is not affected by the level
    agree, stops = _stop_episode(models, box_world, run_episode, 1.0, reject_support=0.2)
    assert agree[-1] == STOP_ACTION and stops[-1]["verdicts"]["STOP"] == "accept"


def test_options_and_privilege(models):
    assert policy_is_privileged("vista", {}) is False
    with pytest.raises(PolicyOptionError, match="reasoner_path"):
        VistaPolicy(**models, reasoner="hf")
    with pytest.raises(PolicyOptionError, match="reasoner_url"):
        VistaPolicy(**models, reasoner="openai")
    with pytest.raises(PolicyOptionError, match="unknown reasoner"):
        VistaPolicy(**models, reasoner="oracle")
    with pytest.raises(PolicyOptionError, match="reject_support=1.5: must be in"):
        VistaPolicy(**models, reject_support=1.5)
    with pytest.raises(PolicyOptionError, match="verifier='owl': must be one of"):
        VistaPolicy(**models, verifier="owl")
    with pytest.raises(PolicyOptionError, match="verifier=clip needs verifier_path"):
        VistaPolicy(**models, verifier="clip")
    with pytest.raises(PolicyOptionError, match="missing.pt"):
        VistaPolicy(**models, verifier_path="/nonexistent/missing.pt")
    with pytest.raises(PolicyOptionError, match="only for reasoner=rules"):
        VistaPolicy(**models, reasoner="openai", reasoner_url="http://x/v1", reject_support=0.2)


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
    assert s.update((0.0, 0.0), 0) == "dynamic"  # the first step: s_t is still 0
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
    assert not ais.refresh_due("static", "static", 5, 8, have_view=False)  # static never inpaints
    assert ais.refresh_due("dynamic", "dynamic", 5, 8, have_view=False)  # nothing drawn yet
    assert not ais.refresh_due("static", "dynamic", 8, 8, have_view=True)
    assert ais.refresh_due("dynamic", "dynamic", 16, 8, have_view=True)
    assert not ais.refresh_due("dynamic", "dynamic", 17, 8, have_view=True)
    assert ais.refresh_due("dynamic", "static", 17, 8, have_view=True)  # switched to dynamic


def test_thresholds_come_from_options_then_calibration(monkeypatch):
    assert ais.resolve_thresholds(0.2, 0.7) == (0.2, 0.7)
    monkeypatch.setattr(ais, "load_thresholds", lambda: {"tau_u": 0.3})
    assert ais.resolve_thresholds(None, None) == (0.3, ais.DEFAULT_TAU)
    assert ais.resolve_thresholds(None, 0.6) == (0.3, 0.6)
