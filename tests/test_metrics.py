"""Golden tests for vista_mani.eval.metrics (SPEC section 4)."""

import functools
import math

import numpy as np
import pytest

from vista_mani.eval.metrics import (
    drop_consecutive_duplicates,
    dtw,
    episode_metrics,
    failure_mode,
    ndtw,
    objectnav_success,
    oracle_success,
    path_length,
    r2r_success,
    sdtw,
    soft_spl,
    spl,
)

# ----------------------------------------------------------------------------- success


def test_timeout_without_stop_never_succeeds_even_at_target():
    assert objectnav_success(False, 0.0, True) is False
    assert r2r_success(False, 0.0) is False


@pytest.mark.parametrize(
    "dist, expected", [(0.0, True), (0.5, True), (0.999, True), (1.0, False), (1.001, False)]
)
def test_objectnav_threshold_is_strict(dist, expected):
    assert objectnav_success(True, dist, True) is expected


def test_stop_with_target_not_visible_fails():
    # target 0.3 m away but behind a wall -> target_visible False
    assert objectnav_success(True, 0.3, False) is False


def test_objectnav_inf_distance_fails_and_nan_raises():
    assert objectnav_success(True, math.inf, True) is False
    with pytest.raises(ValueError, match="horizontal_distance"):
        objectnav_success(True, math.nan, True)


@pytest.mark.parametrize("dist, expected", [(2.999, True), (3.0, False), (3.001, False)])
def test_r2r_threshold_is_strict(dist, expected):
    assert r2r_success(True, dist) is expected


def test_oracle_success():
    assert oracle_success([5.0, 2.0, 0.9, 3.0], 1.0) is True  # passed the target, did not stop
    assert oracle_success([5.0, 1.0, 3.0], 1.0) is False  # strict
    assert oracle_success([5.0, 1.0, 3.0], 1.0, strict=False) is True
    assert oracle_success([], 1.0) is False
    assert oracle_success([math.inf, 2.0], 1.0) is False
    with pytest.raises(ValueError, match="distances_per_step"):
        oracle_success([2.0, math.nan], 1.0)


# ----------------------------------------------------------------------------- path length / SPL


def test_path_length_sums_3d_steps_and_turns_add_zero():
    pos = [[0, 0, 0], [0, 0, 0], [3, 4, 0], [3, 4, 0], [3, 4, 2]]  # 0 + 5 + 0 + 2
    assert path_length(pos) == pytest.approx(7.0)
    assert path_length([[1, 2, 3]]) == 0.0


@pytest.mark.parametrize(
    "s, l_, p, expected",
    [
        (True, 4.0, 5.0, 0.8),  # 4 / max(4, 5)
        (True, 4.0, 4.0, 1.0),
        (True, 4.0, 3.0, 1.0),  # p < l (grid vs continuous) is capped at 1
        (True, 2.5, 10.0, 0.25),
        (False, 4.0, 5.0, 0.0),
        (True, 0.0, 0.0, 1.0),  # l = 0, p = 0 -> S
        (False, 0.0, 0.0, 0.0),
        (True, 0.0, 0.25, 0.0),  # l = 0, p > 0 -> 0 (AllenAct)
    ],
)
def test_spl_hand_values(s, l_, p, expected):
    v = spl(s, l_, p)
    assert v == pytest.approx(expected)
    assert not math.isnan(v)


def test_spl_rejects_unreachable_and_bad_inputs():
    with pytest.raises(ValueError, match="unreachable"):
        spl(False, math.inf, 3.0)
    with pytest.raises(ValueError, match="shortest_path_length"):
        spl(True, math.nan, 3.0)
    with pytest.raises(ValueError, match="shortest_path_length"):
        spl(True, -1.0, 3.0)
    with pytest.raises(ValueError, match="path_length"):
        spl(True, 2.0, -0.1)
    with pytest.raises(ValueError, match="path_length"):
        spl(True, 2.0, math.nan)


@pytest.mark.parametrize(
    "d, l_, p, expected",
    [
        (0.0, 4.0, 5.0, 0.8),  # (1 - 0/4) * 4/5
        (1.0, 4.0, 5.0, 0.6),  # (1 - 1/4) * 4/5
        (2.0, 4.0, 2.0, 0.5),  # (1 - 2/4) * 4/4
        (6.0, 4.0, 5.0, 0.0),  # moved away: clipped at 0
        (math.inf, 4.0, 5.0, 0.0),
        (0.0, 0.0, 0.0, 1.0),  # l = 0: 1 iff p = 0 and d_T = 0
        (0.0, 0.0, 1.0, 0.0),
        (0.5, 0.0, 0.0, 0.0),
    ],
)
def test_soft_spl_hand_values(d, l_, p, expected):
    assert soft_spl(d, l_, p) == pytest.approx(expected)


def test_soft_spl_rejects_unreachable_and_nan():
    with pytest.raises(ValueError, match="unreachable"):
        soft_spl(1.0, math.inf, 3.0)
    with pytest.raises(ValueError, match="final_distance"):
        soft_spl(math.nan, 2.0, 3.0)


# ----------------------------------------------------------------------------- DTW


def _dtw_reference(P, R):
    P, R = np.asarray(P, float), np.asarray(R, float)

    @functools.cache
    def d(i, j):
        c = float(np.linalg.norm(P[i] - R[j]))
        if i == 0 and j == 0:
            return c
        best = math.inf
        if i > 0:
            best = min(best, d(i - 1, j))
        if j > 0:
            best = min(best, d(i, j - 1))
        if i > 0 and j > 0:
            best = min(best, d(i - 1, j - 1))
        return c + best

    return d(len(P) - 1, len(R) - 1)


@pytest.mark.parametrize("seed", range(20))
def test_dtw_exact_vs_bruteforce(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(rng.integers(1, 9), 3))
    R = rng.normal(size=(rng.integers(1, 9), 3))
    assert dtw(P, R) == pytest.approx(_dtw_reference(P, R), rel=1e-12, abs=1e-12)
    assert dtw(P, R) == pytest.approx(dtw(R, P), rel=1e-12)


def test_dtw_identical_is_zero_and_large_is_fast():
    R = np.cumsum(np.random.default_rng(0).normal(size=(50, 3)), axis=0)
    assert dtw(R, R) == 0.0
    P = np.repeat(R, 10, axis=0)  # 500 x 50
    assert dtw(P, R) == 0.0


# Hand computation (z = 0 throughout):
#   P_raw = (0,0) (0,0) (1,0) (2,0); dropping the duplicate gives P = (0,0) (1,0) (2,0); R = (0,1) (2,1)
#   cost  |  R0     R1
#   P0    |  1      sqrt5
#   P1    |  sqrt2  sqrt2
#   P2    |  sqrt5  1
#   D11 = 1, D12 = 1 + sqrt5, D21 = 1 + sqrt2, D22 = sqrt2 + min(1, 1+sqrt5, 1+sqrt2) = 1 + sqrt2,
#   D31 = 1 + sqrt2 + sqrt5, D32 = 1 + min(D22, D31, D21) = 2 + sqrt2  ->  DTW(P, R) = 2 + sqrt2
#   nDTW = exp(-(2 + sqrt2) / (|R| * 3)) = exp(-(2 + sqrt2) / 6) = exp(-0.569036) = 0.566071
#   Without dropping the duplicate the extra (0,0) row adds 1: DTW(P_raw, R) = 3 + sqrt2.
P_RAW = [[0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 0, 0]]
R_REF = [[0, 1, 0], [2, 1, 0]]


def test_ndtw_sdtw_hand_values():
    s2 = math.sqrt(2.0)
    assert dtw(drop_consecutive_duplicates(P_RAW), R_REF) == pytest.approx(2 + s2)
    assert dtw(P_RAW, R_REF) == pytest.approx(3 + s2)
    expected = math.exp(-(2 + s2) / 6.0)
    assert expected == pytest.approx(0.566071, abs=1e-6)
    assert ndtw(P_RAW, R_REF) == pytest.approx(expected)
    assert sdtw(True, P_RAW, R_REF) == pytest.approx(expected)
    assert sdtw(False, P_RAW, R_REF) == 0.0
    # a perfect follower (with turns in place) scores 1
    assert ndtw([[0, 1, 0], [0, 1, 0], [2, 1, 0]], R_REF) == 1.0


def test_dtw_rejects_bad_points():
    with pytest.raises(ValueError, match="P"):
        dtw(np.zeros((0, 3)), R_REF)
    with pytest.raises(ValueError, match="R"):
        dtw(P_RAW, [[0, math.nan, 0]])


# ----------------------------------------------------------------------------- failure taxonomy


@pytest.mark.parametrize(
    "termination, success, seen, expected",
    [
        ("stop", True, True, "success"),
        ("stop", False, True, "vision"),
        ("stop", False, False, "vision"),
        ("timeout", False, False, "exploration"),
        ("timeout", False, True, "planning"),
        ("error", False, True, "error"),
        ("error", False, False, "error"),
    ],
)
def test_failure_mode(termination, success, seen, expected):
    assert failure_mode(termination, success, seen) == expected


def test_failure_mode_rejects_inconsistent():
    with pytest.raises(ValueError, match="termination"):
        failure_mode("crash", False, False)
    with pytest.raises(ValueError, match="success"):
        failure_mode("timeout", True, True)


# ----------------------------------------------------------------------------- episode_metrics


def _episode(**kw):
    # straight 2 m walk along x in 8 MoveAheads plus a turn in place, then Stop
    xs = [0.0, 0.0] + [0.25 * k for k in range(1, 9)] + [2.0]
    pos = np.array([[x, 0.0, 0.0] for x in xs])
    geo = np.maximum(0.0, 1.5 - pos[:, 0])
    hor = np.abs(2.6 - pos[:, 0])
    args = dict(
        stopped=True,
        horizontal_distance=float(hor[-1]),
        target_visible=True,
        shortest_path_length=1.5,
        positions=pos,
        geodesic_distances=geo,
        horizontal_distances=hor,
        target_ever_seen=True,
        termination="stop",
    )
    args.update(kw)
    return args


def test_episode_metrics_success():
    m = episode_metrics(**_episode())
    assert set(m) == {
        "success",
        "spl",
        "soft_spl",
        "distance_to_goal",
        "oracle_success",
        "trajectory_length",
        "steps",
        "failure_mode",
    }
    assert m["success"] is True
    assert m["trajectory_length"] == pytest.approx(2.0)
    assert m["spl"] == pytest.approx(0.75)  # 1.5 / 2.0
    assert m["soft_spl"] == pytest.approx(0.75)  # d_T = 0
    assert m["distance_to_goal"] == 0.0
    assert m["oracle_success"] is True
    assert m["steps"] == 10
    assert m["failure_mode"] == "success"


def test_episode_metrics_timeout_and_reference():
    m = episode_metrics(
        **_episode(stopped=False, termination="timeout"), reference_path=[[0, 0, 0], [2, 0, 0]]
    )
    assert m["success"] is False and m["spl"] == 0.0
    assert m["oracle_success"] is True  # passed within 1 m of the target
    assert m["failure_mode"] == "planning"
    assert 0.0 < m["ndtw"] <= 1.0 and m["sdtw"] == 0.0


def test_episode_metrics_rejects_inconsistent_stop_and_unreachable():
    with pytest.raises(ValueError, match="termination"):
        episode_metrics(**_episode(stopped=False))
    with pytest.raises(ValueError, match="unreachable"):
        episode_metrics(**_episode(shortest_path_length=math.inf))
