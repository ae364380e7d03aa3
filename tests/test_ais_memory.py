"""The Adaptive Imagination Scheduler's rules, its calibration to a static share, the immediate goal
of dynamic imagination, and the alignment memory on ray-cast frames (no rendering, no models)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vista_mani.agents.nav.mapping import Pose2D
from vista_mani.agents.vista import ais
from vista_mani.agents.vista.alignment_memory import AlignmentMemory, AlignmentMemoryError
from vista_mani.agents.vista.captions.template import TemplateCaptioner, article
from vista_mani.offline.ais_calibrate import joint_share, thresholds_for_share, trace_values


# ----------------------------------------------------------------------------- scheduler
def _walk(sched, steps, start=0, entropy=0.2, similarity=0.9, blocked=0, period=4):
    """Modes and refresh decisions of ``steps`` moves 0.5 m apart along +x."""
    modes, refresh = [], []
    for t in range(start, start + steps):
        modes.append(sched.update((0.5 * t, 0.0), blocked, entropy=entropy, similarity=similarity))
        refresh.append(sched.refresh_due(t, period, have_view=t > 0))
    return modes, refresh


def test_static_mode_persists_while_sure_and_similar():
    s = ais.ImaginationScheduler(0.5, 0.8)
    modes, refresh = _walk(s, 6)
    assert modes == ["static"] * 6 and s.uncertainty == pytest.approx(0.1)
    assert not any(refresh)  # static mode never inpaints, not even before a first view
    assert s.static_steps == 6 and s.previous_mode == "static"


def test_dynamic_when_similarity_drops_or_uncertainty_rises():
    s = ais.ImaginationScheduler(0.5, 0.8)
    _walk(s, 3)
    modes, refresh = _walk(s, 6, start=3, similarity=0.6, period=4)
    assert modes == ["dynamic"] * 6
    # redrawn on entering dynamic mode (t=3), then every 4 steps from that redraw (t=7)
    assert refresh == [True, False, False, False, True, False]
    modes, _ = _walk(s, 2, start=9)
    assert modes == ["static"] * 2
    # unsure (entropy 1) and stuck (3 blocked moves): u = 1
    modes, refresh = _walk(s, 2, start=11, entropy=1.0, blocked=3)
    assert modes == ["dynamic"] * 2 and s.uncertainty == 1.0 and refresh == [True, False]


def test_hysteresis_keeps_static_within_the_margin():
    s = ais.ImaginationScheduler(0.5, 0.8, margin=0.05)
    assert _walk(s, 1)[0] == ["static"]
    assert _walk(s, 2, start=1, similarity=0.77)[0] == ["static"] * 2
    assert _walk(s, 1, start=3, similarity=0.74)[0] == ["dynamic"]
    assert _walk(s, 1, start=4, similarity=0.77)[0] == ["dynamic"]  # entering needs s > tau_s
    with pytest.raises(ValueError, match="margin"):
        ais.ImaginationScheduler(0.5, 0.8, margin=-0.1)


def test_spin_steps_do_not_sit_on_tau_u():
    s = ais.ImaginationScheduler(ais.DEFAULT_TAU, 0.8)
    for _ in range(12):  # the initial spin: no reasoner yet, turning in place
        s.update((0.0, 0.0), 0, similarity=0.5)
        assert s.uncertainty == 0.0 != s.tau_u
    assert s.positions == [(0.0, 0.0)]  # a turn is not a revisit
    for t in range(1, 4):
        s.update((0.25 * t, 0.0), 0, similarity=0.5)
    assert s.deviation == 0.0
    s.update((1.0, 0.0), 0, entropy=0.6, similarity=0.5)  # the reasoner has run
    assert s.uncertainty == pytest.approx(0.3)


def test_refresh_due_rules():
    assert not ais.refresh_due("static", "dynamic", 8, 8, have_view=False)
    assert not ais.refresh_due("none", "none", 8, 8, have_view=False)
    assert ais.refresh_due("dynamic", "dynamic", 3, 8, have_view=False)
    assert ais.refresh_due("dynamic", "static", 3, 8, have_view=True)
    assert ais.refresh_due("dynamic", "dynamic", 11, 8, have_view=True, last_refresh=3)
    assert not ais.refresh_due("dynamic", "dynamic", 10, 8, have_view=True, last_refresh=3)
    # re-entering dynamic mode reuses a drawing less than a period old, redraws an older one
    assert not ais.refresh_due("dynamic", "static", 6, 8, have_view=True, last_refresh=3)
    assert ais.refresh_due("dynamic", "static", 12, 8, have_view=True, last_refresh=3)


def test_mode_flapping_redraws_at_most_once_per_period():
    s = ais.ImaginationScheduler(0.5, 0.8)
    redraws = []
    for t in range(24):  # s_t alternates around tau_s: the mode switches every step
        s.update((0.5 * t, 0.0), 0, entropy=0.2, similarity=0.9 if t % 2 else 0.6)
        redraws.append(s.refresh_due(t, 8, have_view=t > 0))
    assert redraws.count(True) == 3 and redraws.index(True) == 0


def test_threshold_files_of_both_schemas_load(tmp_path):
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"schema_version": 1, "tau_u": 0.5, "tau_s": 0.93}))
    assert ais.load_thresholds(p)["tau_s"] == 0.93
    p.write_text(json.dumps({"schema_version": 2, "tau_u": 0.4, "tau_s": 0.9, "static_share": 0.4}))
    assert ais.load_thresholds(p)["static_share"] == 0.4
    p.write_text(json.dumps({"schema_version": 2, "tau_u": 0.4, "tau_s": 0.9}))
    with pytest.raises(ais.ThresholdsError, match="static_share"):
        ais.load_thresholds(p)
    p.write_text(json.dumps({"schema_version": 3, "tau_u": 0.4, "tau_s": 0.9}))
    with pytest.raises(ais.ThresholdsError, match="schema_version=3"):
        ais.load_thresholds(p)
    assert ais.load_thresholds(tmp_path / "none.json") == {}


# ----------------------------------------------------------------------------- calibration
@pytest.mark.parametrize("share", [0.1, 0.25, 0.4, 0.6])
def test_thresholds_for_share_reaches_the_share(share):
    rng = np.random.default_rng(0)
    u = rng.uniform(size=3000)
    u[:600] = 0.0  # ties: steps before the reasoner ran on a straight path
    s = 0.9 - 0.1 * u + 0.03 * rng.normal(size=3000)  # anticorrelated, as when on course
    tau_u, tau_s = thresholds_for_share(u, s, share)
    assert joint_share(u, s, tau_u, tau_s) == pytest.approx(share, abs=0.02)


def test_thresholds_for_share_checks_its_input(tmp_path):
    with pytest.raises(ValueError, match="share=1.0"):
        thresholds_for_share([0.1, 0.2], [0.9, 0.8], 1.0)
    with pytest.raises(ValueError, match="equal"):
        thresholds_for_share([0.1, 0.2], [0.9], 0.4)
    rows = [{"u": 0.0, "s": 0.1, "agent_mode": "spin"}, {"u": 0.3, "s": 0.9, "agent_mode": "x"}]
    (tmp_path / "ep.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    assert trace_values(tmp_path) == ([0.3], [0.9], 1)


# ----------------------------------------------------------------------------- immediate goal
def test_immediate_goal_from_commonsense_priors():
    cap = TemplateCaptioner()
    tv, tv_caption = cap.immediate("a television", "Television")
    clock, _ = cap.immediate("an alarm clock", "AlarmClock")
    assert tv != clock and tv == "TV stand"  # the co-occurrence key is "tv_stand"
    assert tv_caption == f"{article(cap.priors['room_of_furniture']['TV stand'])} with a TV stand"
    ranking = cap.immediate_ranking("an alarm clock", "AlarmClock")
    assert ranking[0] == clock and sorted(ranking) == sorted(cap.immediate_ranking("x", None))
    assert cap.immediate("an alarm clock", "AlarmClock", exclude=[clock])[0] == ranking[1]
    assert cap.immediate("a television", "Television", exclude=["tv_stand"])[0] != "TV stand"
    assert cap.immediate("an alarm clock", "AlarmClock", exclude=ranking)[0] == ranking[0]


def test_immediate_goal_reads_the_furniture_a_description_names():
    cap = TemplateCaptioner()
    assert cap.immediate("the mug on the desk", None)[0] == "desk"
    assert cap.immediate("the blue alarm clock under the table", None)[0] == "table"
    assert cap.immediate("the red thing next to the TV stand", None) == (
        "TV stand",
        "a living room with a TV stand",
    )
    # an unknown goal naming nothing: the static caption's furniture, else the most common one
    assert cap.immediate_ranking("the shiny red thing", None)[0] in cap.immediate_ranking("x")
    # a category read from the free text ("clock" -> AlarmClock) ranks like the category
    assert cap.immediate("the small clock", None) == cap.immediate("x", "AlarmClock")


# ----------------------------------------------------------------------------- alignment memory
@pytest.fixture
def room(box_world):
    """A 4 x 4 m room with the target (a 0.2 m box, 0.5 m tall) 1 m ahead of the start."""
    return box_world.BoxWorld(boxes=((1.0, -0.1, 0.0, 1.2, 0.1, 0.5),), target=0)


def _add(mem, world, x, y, yaw, attention=None):
    obs = world.observation(x, y, yaw)
    att = obs["target_mask"].astype(np.float32) if attention is None else attention
    mem.update(att, obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D(x, y, yaw))


def test_a_detection_adds_evidence_at_its_cell_and_a_miss_removes_it(room):
    mem = AlignmentMemory()
    _add(mem, room, 0.0, 0.0, 0.0)
    assert mem.value((1.0, 0.0)) == pytest.approx(0.8)  # one update per cell and frame
    assert mem.value((1.5, 0.6)) == pytest.approx(-0.4)  # floor seen beside it: nothing there
    assert mem.peak_near((1.0, 0.0), 0.15) == pytest.approx(1 / (1 + np.exp(-0.8)), abs=1e-6)
    hits = mem.cells_above(0.6)
    assert (
        len(hits) and np.all(np.abs(hits[:, 0] - 1.0) < 0.11) and np.all(np.abs(hits[:, 1]) < 0.2)
    )
    assert (
        mem.support(np.array([[1.0, 0.0]]), 0.05) > 0.6 > mem.support(np.array([[1.5, 0.6]]), 0.1)
    )
    # the same cell seen again without a detection: negative evidence
    _add(mem, room, 0.0, 0.0, 0.0, attention=np.zeros((room.size, room.size), np.float32))
    assert mem.value((1.0, 0.0)) == pytest.approx(0.4)
    assert mem.peak_near((-1.5, -1.5), 0.3) == 0.0  # behind the camera: never seen
    assert mem.support(np.array([[-1.5, -1.5]]), 0.3) == 0.0
    mem.reset()
    assert mem.value((1.0, 0.0)) == 0.0 and len(mem.cells_above(0.5)) == 0


def test_out_of_range_depth_adds_nothing(room):
    mem = AlignmentMemory(max_range=0.5)  # the floor starts 0.88 m ahead of a level camera
    _add(mem, room, 0.0, 0.0, 0.0)
    assert not mem.observed.any() and mem.value((1.0, 0.0)) == 0.0
    assert mem.peak_near((1.0, 0.0), 1.0) == 0.0
    with pytest.raises(AlignmentMemoryError, match="miss_logodds=0.4"):
        AlignmentMemory(miss_logodds=0.4)
    with pytest.raises(AlignmentMemoryError, match="attention shape"):
        _add(mem, room, 0.0, 0.0, 0.0, attention=np.zeros((3, 3), np.float32))
