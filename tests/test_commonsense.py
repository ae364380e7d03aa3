"""Commonsense frontier scoring: priors from the shipped train statistics, evidence from the camera."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vista_mani.agents.nav.commonsense import CommonsenseError, CommonsenseScorer, load_stats
from vista_mani.agents.nav.frontier import Frontier, FrontierContext
from vista_mani.agents.nav.mapping import Pose2D


class _MaskLandmarks:
    """Test double for the landmark localizer: a fixed mask for one query, nothing for the others."""

    threshold = 0.5

    def __init__(self, query: str, mask: np.ndarray):
        self.query, self.mask = query, mask

    def relevance_many(self, observation, texts):
        return np.stack([self.mask if t == self.query else np.zeros_like(self.mask) for t in texts])


def _obs(depth_m: float = 2.0):
    h = w = 64
    f = w / 2  # 90 deg FOV
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    # camera -> body: camera z forward = body x, camera x right = body -y, camera y down = body -z
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    T[2, 3] = 0.88
    return {
        "depth": np.full((h, w), depth_m, np.float32),
        "intrinsics": K,
        "camera_pose": T,
        "rgb": np.zeros((h, w, 3), np.uint8),
    }


def _frontier(x, y, dist):
    return Frontier((x, y), 10, (x, y), (0, 0), dist, 0.0, np.zeros((0, 2)), np.zeros((0, 2)))


def _ctx():
    return FrontierContext((0.0, 0.0), 0.0, "mug", 1, 0.05)


def test_shipped_statistics_are_sensible():
    stats = load_stats()
    lift = stats["lift"]
    assert lift["Television"]["tv_stand"] > 1.5 and lift["Laptop"]["desk"] > 1.5
    assert lift["Mug"]["counter"] > lift["Mug"]["bed"]
    assert stats["category_nouns"]["coffee mug"] == "Mug"


def test_goal_text_sets_priors():
    sc = CommonsenseScorer(landmarks=_MaskLandmarks("x", np.zeros((4, 4))))
    sc.reset("mug")
    assert sc.category == "Mug"
    i_counter, i_bed = sc.furniture.index("counter"), sc.furniture.index("bed")
    assert sc.prior[i_counter] > 0 and sc.prior[i_counter] > sc.prior[i_bed]
    # a description naming furniture adds +2 to that furniture's prior
    sc.reset("apple")
    plain = sc.prior.copy()
    sc.reset("the little red apple sitting on the desk next to the laptop")
    assert sc.category == "Apple"
    i_desk = sc.furniture.index("desk")
    assert sc.prior[i_desk] == pytest.approx(plain[i_desk] + 2.0)
    assert np.delete(sc.prior, i_desk) == pytest.approx(np.delete(plain, i_desk))
    sc.reset("the TV stand")  # longest noun first: this names furniture, not a television
    assert sc.category is None
    sc.reset("something shiny")
    assert sc.category is None and not np.any(sc.prior)


def test_evidence_reorders_frontiers():
    """A frontier next to a seen counter beats a nearer one when looking for a mug."""
    mask = np.zeros((64, 64), np.float32)
    mask[20:44, 20:44] = 1.0  # straight ahead, 2 m away -> map x ~ 2
    sc = CommonsenseScorer(landmarks=_MaskLandmarks("counter", mask), every=1)
    sc.reset("mug")
    near_door, by_counter = _frontier(-1.5, 0.0, 1.5), _frontier(2.5, 0.0, 2.5)
    before = sc([near_door, by_counter], _ctx())
    assert before[0] > before[1]  # nothing seen yet: nearest first
    sc.observe(_obs(2.0), Pose2D(0.0, 0.0, 0.0), None)
    after = sc([near_door, by_counter], _ctx())
    assert after[1] > after[0]
    # the same evidence does not help a goal with no affinity for counters beyond its prior
    sc.reset("television")
    sc.observe(_obs(2.0), Pose2D(0.0, 0.0, 0.0), None)
    tv = sc([near_door, by_counter], _ctx())
    assert tv[0] > tv[1]


def test_bad_statistics_file_is_named(tmp_path):
    bad = tmp_path / "c.json"
    bad.write_text(json.dumps({"lift": {}}))
    with pytest.raises(CommonsenseError, match="category_nouns"):
        load_stats(bad)
    with pytest.raises(CommonsenseError, match="no co-occurrence"):
        load_stats(tmp_path / "missing.json")
