"""The goal map that forgets (:mod:`vista_mani.agents.nav.goal_map`) on synthetic ray-cast frames, and
the CoW decisions that rest on it: no Stop on an unconfirmed candidate, no second try at a rejected
instance."""

from __future__ import annotations

import numpy as np
import pytest

from vista_mani.agents.localizers import base as loc_base
from vista_mani.agents.localizers.base import Localizer
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.nav.goal_map import GoalInstance, GoalMap, GoalMapConfig, GoalMapError
from vista_mani.agents.nav.mapping import Pose2D
from vista_mani.envs.actions import STOP


def _frame(gmap, world, x, y, yaw, horizon=0.0, mask=None, step=0):
    """Render the world at a pose and add it with ``mask`` (default: the target mask) as relevance."""
    obs = world.observation(x, y, yaw, horizon)
    rel = (obs["target_mask"] if mask is None else mask).astype(np.float32)
    pose = Pose2D(x, y, yaw)
    return gmap.update(rel, obs["depth"], obs["intrinsics"], obs["camera_pose"], pose, 0.5, step)


def _patch(world, rows=slice(50, 60), cols=slice(50, 60)):
    m = np.zeros((world.size, world.size), dtype=bool)
    m[rows, cols] = True
    return m


@pytest.fixture
def room(box_world):
    """A 4 x 4 m room with the target (a 0.2 m box, 0.5 m tall) 1 m ahead of the start."""
    return box_world.BoxWorld(boxes=((1.0, -0.1, 0.0, 1.2, 0.1, 0.5),), target=0)


def test_negative_evidence_removes_a_spurious_detection(room):
    g = GoalMap()
    # a false detection on the wall 2 m to the left, then the same wall seen again without it
    ev = _frame(g, room, 0.0, 0.0, 90.0, mask=_patch(room))
    assert ev.pixels == 100 and len(g.candidates()) == 1
    assert g.candidates()[0].centroid[1] == pytest.approx(2.0, abs=0.1)
    _frame(g, room, 0.0, 0.0, 90.0, mask=_patch(room, cols=slice(0, 0)), step=1)
    assert g.instances == [] and g.candidates() == []
    # the real target seen the same way stays: it is detected again
    _frame(g, room, 0.0, 0.0, 0.0, step=2)
    _frame(g, room, 0.0, 0.0, 0.0, step=3)
    assert len(g.instances) == 1 and g.instances[0].centroid[0] == pytest.approx(1.05, abs=0.1)


def test_frame_evidence_keeps_the_image_pixel_of_every_point(room):
    """The agent's verifier crops the detected component an instance owns: the pixels must match."""
    g = GoalMap()
    ev = _frame(g, room, 0.0, 0.0, 90.0, mask=_patch(room))
    assert ev.pixel_rc.shape == (len(ev.points), 2) == (100, 2)
    assert set(map(tuple, ev.pixel_rc)) == set(map(tuple, np.argwhere(_patch(room))))
    assert np.all(ev.owner == g.candidates()[0].id)


def test_floor_under_a_table_does_not_erase_what_stands_on_it(box_world):
    # a table top (0.70-0.75 m, floating: its legs do not matter here) with the target on it
    w = box_world.BoxWorld(
        boxes=((1.0, -0.4, 0.70, 1.6, 0.4, 0.75), (1.25, -0.05, 0.75, 1.35, 0.05, 0.85)), target=1
    )
    g = GoalMap()
    _frame(g, w, 0.0, 0.0, 0.0)
    (inst,) = g.instances
    assert inst.target_height == pytest.approx(0.8, abs=0.06)
    # tilted down 60 deg: the floor under the table is in view, the top and the target are not
    obs = w.observation(0.0, 0.0, 0.0, 60.0)
    assert not obs["target_mask"].any()
    _frame(g, w, 0.0, 0.0, 0.0, horizon=60.0, step=1)
    assert [i.id for i in g.instances] == [inst.id]
    # ... while a false detection on the floor is erased by the floor seen again
    g2 = GoalMap()
    _frame(g2, w, 0.0, 0.0, 90.0, horizon=60.0, mask=_patch(w, rows=slice(90, 100)))
    assert len(g2.instances) == 1 and g2.instances[0].target_height < 0.05
    _frame(g2, w, 0.0, 0.0, 90.0, horizon=60.0, mask=_patch(w, rows=slice(0, 0)), step=1)
    assert g2.instances == []


def test_confirmation_needs_two_viewpoints_or_several_consistent_frames(room):
    # the same viewpoint: confirmed only at the consistent_frames-th frame
    g = GoalMap(GoalMapConfig(consistent_frames=4))
    for t in range(3):
        _frame(g, room, 0.0, 0.0, 0.0, step=t)
        assert [i.state for i in g.instances] == ["candidate"]
    _frame(g, room, 0.0, 0.0, 0.0, step=3)
    assert [i.state for i in g.targets()] == ["confirmed"] and g.instances[0].frames_seen == 4
    # a second viewpoint confirms at the second frame: 0.25 m away, or 30 deg of yaw ...
    for second in ((-0.25, 0.0, 0.0), (0.0, 0.0, 30.0)):
        g = GoalMap()
        _frame(g, room, 0.0, 0.0, 0.0)
        _frame(g, room, *second, step=1)
        assert len(g.targets()) == 1 and len(g.targets()[0].viewpoints) == 2
    # ... but 0.1 m and 0 deg is the same viewpoint
    g = GoalMap()
    _frame(g, room, 0.0, 0.0, 0.0)
    _frame(g, room, -0.1, 0.0, 0.0, step=1)
    assert g.targets() == [] and g.candidates()[0].frames_seen == 2


def test_instance_ids_are_stable_across_frames(box_world):
    boxes = ((1.5, -1.1, 0.0, 1.7, -0.9, 0.5), (1.5, 0.9, 0.0, 1.7, 1.1, 0.5))
    w, w1 = (box_world.BoxWorld((-3.0, -3.0, 3.0, 3.0), boxes, target=k) for k in (0, 1))
    g = GoalMap()
    ids = None
    for t, x in enumerate((0.0, -0.25, -0.5, -0.75, -1.0)):
        both = w.render(x, 0.0, 0.0, 0.0)[1] | w1.render(x, 0.0, 0.0, 0.0)[1]
        _frame(g, w, x, 0.0, 0.0, mask=both, step=t)
        now = {round(float(i.centroid[1])): i.id for i in g.instances}
        assert sorted(now) == [-1, 1]
        ids = ids or now
        assert now == ids
    assert ids[-1] != ids[1] and all(i.state == "confirmed" for i in g.targets())
    # forgotten, then found again: a new id
    near = box_world.BoxWorld()  # the wall 2 m away: one frame without it erases the patch
    g2 = GoalMap()
    _frame(g2, near, 0.0, 0.0, 90.0, mask=_patch(near))
    (first,) = g2.instances
    _frame(g2, near, 0.0, 0.0, 90.0, mask=_patch(near, cols=slice(0, 0)), step=1)
    assert g2.instances == []
    _frame(g2, near, 0.0, 0.0, 90.0, mask=_patch(near), step=2)
    assert [i.id for i in g2.instances] == [first.id + 1]


def _rejected_target(room) -> tuple[GoalMap, GoalInstance]:
    """A goal map whose one confirmed instance (seen twice from afar) was rejected."""
    g = GoalMap()
    _frame(g, room, -1.0, 0.0, 0.0)
    _frame(g, room, -1.25, 0.0, 0.0, step=1)
    (inst,) = g.targets()
    g.reject(inst.id)
    return g, inst


def test_a_rejected_instance_stays_rejected_unless_seen_up_close(room):
    g, inst = _rejected_target(room)
    assert g.targets() == [] and g.candidates() == [] and g.instance(inst.id).state == "rejected"
    # seen again and again from afar: still nothing to approach
    for t in range(2, 12):
        _frame(g, room, -1.0 - 0.1 * (t % 3), 0.0, 30.0 * (t % 2), step=t)
        assert g.instances == []
    # two close, clear views (what it failed to show) from two viewpoints bring it back
    _frame(g, room, 0.3, 0.0, 0.0, step=12)
    assert g.instances == []
    ev = _frame(g, room, 0.3, 0.0, 30.0, step=13)
    assert [i.id for i in g.targets()] == [inst.id]
    assert g.verify(inst.id, ev, Pose2D(0.3, 0.0, 30.0))
    with pytest.raises(GoalMapError, match="no active instance"):
        g.reject(999)


def test_verify_needs_a_confirmed_instance_close_and_large(room):
    g = GoalMap(GoalMapConfig(verify_min_pixels=12, stop_distance=0.95))
    ev = _frame(g, room, 0.2, 0.0, 0.0)
    (inst,) = g.instances
    assert ev.instance_pixels[inst.id] > 12 and ev.instance_nearest[inst.id] < 0.95
    assert not g.verify(inst.id, ev, Pose2D(0.2, 0.0, 0.0))  # a candidate
    ev = _frame(g, room, 0.2, 0.0, 30.0, step=1)
    assert g.verify(inst.id, ev, Pose2D(0.2, 0.0, 30.0))
    ev = _frame(g, room, -0.5, 0.0, 0.0, step=2)  # 1.5 m: confirmed, but too far
    assert not g.verify(inst.id, ev, Pose2D(-0.5, 0.0, 0.0))
    few = np.zeros_like(room.render(0.2, 0.0, 0.0, 0.0)[1])
    rr, cc = np.nonzero(room.render(0.2, 0.0, 0.0, 0.0)[1])
    few[rr[:5], cc[:5]] = True
    ev = _frame(g, room, 0.2, 0.0, 0.0, mask=few, step=3)
    assert not g.verify(inst.id, ev, Pose2D(0.2, 0.0, 0.0))
    # a detection that covers little of the surface seen in the instance's cells
    full = room.render(0.2, 0.0, 0.0, 0.0)[1]
    ev = _frame(g, room, 0.2, 0.0, 0.0, step=4)
    assert ev.instance_share[inst.id] > 0.9 and g.verify(inst.id, ev, Pose2D(0.2, 0.0, 0.0))
    half = full & (np.arange(full.shape[1]) % 6 == 0)[None, :]  # every 6th column of the box
    ev = _frame(g, room, 0.2, 0.0, 0.0, mask=half, step=5)
    assert ev.instance_pixels[inst.id] >= 12 and ev.instance_share[inst.id] < 0.3
    strict = GoalMap(GoalMapConfig(verify_min_share=0.3))
    for t, yaw in enumerate((0.0, 30.0)):
        _frame(strict, room, 0.2, 0.0, yaw, step=t)
    (sid,) = [i.id for i in strict.targets()]
    ev = _frame(strict, room, 0.2, 0.0, 0.0, mask=half, step=2)
    assert not strict.verify(sid, ev, Pose2D(0.2, 0.0, 0.0))
    ev = _frame(strict, room, 0.2, 0.0, 0.0, step=3)
    assert strict.verify(sid, ev, Pose2D(0.2, 0.0, 0.0))


def test_stop_quantile_ignores_a_mask_that_bleeds_onto_the_nearer_floor(room):
    """At 1.1 m from the box, a mask that also covers the floor in front of it (0.89-1.1 m) puts its
    nearest point inside ``stop_distance``; the median of its points does not, so with
    ``stop_quantile`` 0.5 the agent must come closer, where the box itself verifies."""
    results = {}
    for q in (0.0, 0.5):
        g = GoalMap(GoalMapConfig(stop_quantile=q))
        for t, yaw in enumerate((0.0, 30.0)):
            _frame(g, room, 0.2, 0.0, yaw, step=t)
        (inst,) = g.targets()
        m = room.observation(-0.1, 0.0, 0.0)["target_mask"]
        rr, cc = np.nonzero(m)
        bleed = m.copy()
        bleed[rr.max() + 1 :, cc.min() : cc.max() + 1] = True
        ev = _frame(g, room, -0.1, 0.0, 0.0, mask=bleed, step=2)
        assert ev.instance_nearest[inst.id] < 0.95
        far = g.verify(inst.id, ev, Pose2D(-0.1, 0.0, 0.0))
        ev = _frame(g, room, 0.2, 0.0, 0.0, step=3)
        results[q] = (far, g.verify(inst.id, ev, Pose2D(0.2, 0.0, 0.0)))
    assert results == {0.0: (True, True), 0.5: (False, True)}
    with pytest.raises(GoalMapError, match="stop_quantile=1.5"):
        GoalMapConfig(stop_quantile=1.5)


def test_config_errors_name_the_field():
    with pytest.raises(GoalMapError, match="cell_size=0.0"):
        GoalMapConfig(cell_size=0.0)
    with pytest.raises(GoalMapError, match="miss_logodds=0.5"):
        GoalMapConfig(miss_logodds=0.5)
    with pytest.raises(GoalMapError, match="confirm_frames=-1"):
        GoalMapConfig(confirm_frames=-1)
    with pytest.raises(GoalMapError, match=r"relevance shape \(2, 2\)"):
        GoalMap().update(np.zeros((2, 2)), np.ones((3, 3)), np.eye(3), np.eye(4), Pose2D(), 0.5, 0)


# --------------------------------------------------------------------------- the agent


class MaskLocalizer(Localizer):
    """Non-privileged stand-in that reads a test-only key (``test_mask``)."""

    privileged = False
    threshold = 0.5

    def relevance(self, observation: dict) -> np.ndarray:
        return np.asarray(observation["test_mask"], dtype=np.float32)


@pytest.fixture
def mask_localizer(monkeypatch):
    monkeypatch.setitem(loc_base._REGISTRY, "test_goal_mask", MaskLocalizer)
    return "test_goal_mask"


class Recording(CowPolicy):
    """Records, after each decision, the target it went for and the instance states."""

    def reset(self, task):
        super().reset(task)
        self.log = []

    def act(self, observation):
        a = super().act(observation)
        states = {i.id: i.state for i in self.goal_map.instances}
        states.update({i: "rejected" for i in self.goal_map._rejected})
        self.log.append((a, self.mode, self._target_id, states))
        return a


def test_an_unconfirmed_candidate_never_triggers_stop(box_world, run_episode):
    # the target right ahead, fully visible and close on every frame, but nothing can confirm it
    w = box_world.BoxWorld(boxes=((0.7, -0.1, 0.0, 0.9, 0.1, 0.9),), target=0)
    p = Recording(confirm_frames=1000, consistent_frames=1000)
    actions, _, _ = run_episode(p, w, max_steps=60)
    assert STOP not in actions
    assert p.log[0][1] == "exploit"  # it did go for the candidate
    assert all(s != "confirmed" for _, _, _, st in p.log for s in st.values())
    # with the default rules the same episode stops within a few steps
    actions, _, _ = run_episode(CowPolicy(), w, max_steps=60)
    assert actions[-1] == STOP and len(actions) <= 3


def test_a_rejected_instance_is_not_approached_again(mask_localizer, box_world, run_episode):
    # a "lookalike" the localizer always fires on, that can never pass the close look
    w = box_world.BoxWorld(
        room=(-2.0, -2.0, 3.0, 2.0), boxes=((2.0, -0.1, 0.0, 2.2, 0.1, 0.5),), target=0
    )
    p = Recording(localizer=mask_localizer, min_stop_pixels=10**6, max_verify_attempts=2)
    actions, _, _ = run_episode(p, w, max_steps=150)
    assert STOP not in actions
    rejected_at = next(t for t, (_, _, _, st) in enumerate(p.log) if "rejected" in st.values())
    (rid,) = [i for i, s in p.log[rejected_at][3].items() if s == "rejected"]
    assert any(target == rid for _, _, target, _ in p.log[:rejected_at])
    after = p.log[rejected_at + 1 :]
    assert len(after) > 20
    assert all(target != rid for _, _, target, _ in after)
    assert all(st.get(rid) == "rejected" for _, _, _, st in after)
    assert all(mode != "exploit" for _, mode, _, _ in after)


def test_the_last_resort_restores_the_most_doubtful_rejection_only_when_the_budget_ends(room):
    from vista_mani.agents.vista.last_resort import LastResort

    g, inst = _rejected_target(room)
    lr = LastResort()
    lr.reset(250)
    here = Pose2D(-1.0, 0.0, 0.0)
    assert lr.due(200, g, here) is None  # nothing noted as rejected by stage 2
    lr.note_reject(inst.id, 0.15)
    back = lr.steps_back(g, inst.id, here)
    assert 16 < back < 40
    assert lr.due(int(250 - back) - 1, g, here) is None  # the search may still find the goal
    assert lr.due(int(250 - back) + 1, g, here) == inst.id == lr.active
    assert [i.id for i in g.targets()] == [inst.id]  # back as a confirmed instance
    assert lr.due(249, g, here) is None  # once per episode
    _frame(g, room, -1.0, 0.0, 0.0, step=2)  # the update that rebuilds its region
    off = LastResort(enabled=False)
    off.reset(250)
    g.reject(inst.id)
    off.note_reject(inst.id, 0.15)
    assert off.due(249, g, here) is None and g.targets() == []
    with pytest.raises(KeyError):
        g.restore(inst.id + 7)
