"""Policy API, option coercion, registry and baselines (no simulator needed)."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import subprocess
import sys
import types

import numpy as np
import pytest

from vista_mani.agents import (
    ACTION_NAMES,
    PRIVILEGED_KEYS,
    BasePolicy,
    Policy,
    PolicyOptionError,
    TaskSpec,
    UnknownPolicyError,
    action_to_index,
    coerce_options,
    list_policies,
    make_policy,
    parse_agent_opts,
    register_policy,
    resolve_policy,
)
from vista_mani.agents import registry as reg
from vista_mani.agents.api import SENSOR_KEYS, PolicyGrantError, batch_method, granted_keys
from vista_mani.agents.baselines import ForwardPolicy, OraclePolicy, RandomPolicy
from vista_mani.envs import actions


def task(seed=0, **kw):
    base = dict(
        task="objectnav",
        target_category="Mug",
        instruction=None,
        preset={"name": "cow", "max_steps": 250},
        episode_id="e0",
        seed=seed,
    )
    base.update(kw)
    return TaskSpec(**base)


# --------------------------------------------------------------------------- TaskSpec / Policy


def test_taskspec_has_only_public_fields():
    names = {f.name for f in dataclasses.fields(TaskSpec)}
    assert names == {
        "task",
        "target_category",
        "instruction",
        "preset",
        "episode_id",
        "action_names",
        "seed",
    }
    leaky = {"target_position", "target_instance_id", "shortest_path", "initial_position", "scene"}
    assert not names & leaky
    t = task()
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.seed = 3  # type: ignore[misc]
    assert t.max_steps == 250 and t.action_names == ACTION_NAMES


def test_action_names_are_the_envs():
    assert ACTION_NAMES is actions.ACTIONS  # one definition
    assert ACTION_NAMES[actions.MOVE_AHEAD] == "MoveAhead" and ACTION_NAMES[actions.STOP] == "Stop"


def test_privileged_keys_cover_interface():
    assert set(PRIVILEGED_KEYS) == {"segmentation", "target_mask", "agent_pose", "oracle_action"}


@pytest.mark.parametrize(
    "action, expected",
    [
        (0, 0),
        (5, 5),
        (np.int64(3), 3),
        (np.array(2), 2),
        ("Stop", 5),
        (np.str_("MoveAhead"), 0),
        (None, None),
        (6, None),
        (-1, None),
        (True, None),
        (2.0, None),
        ("stop", None),
        ("Jump", None),
        ([1], None),
        ({"a": 1}, None),
        (np.array([1, 2]), None),
    ],
)
def test_action_to_index(action, expected):
    assert action_to_index(action) == expected


def test_basepolicy_is_a_policy_and_seeds_rng():
    p = RandomPolicy()
    assert isinstance(p, Policy) and not p.privileged
    p.reset(task(seed=7))
    a = [p.act({}) for _ in range(50)]
    p.reset(task(seed=7))
    assert [p.act({}) for _ in range(50)] == a
    p.reset(task(seed=8))
    assert [p.act({}) for _ in range(50)] != a
    assert set(a) <= set(range(len(actions.ACTIONS)))
    assert batch_method("random", RandomPolicy) is None  # no act_batch: driven per slot by act


# --------------------------------------------------------------------------- options


class Opts(BasePolicy):
    def __init__(
        self,
        steps: int = 3,
        scale: float = 1.0,
        verbose: bool = False,
        name: str = "x",
        limit: int | None = None,
        untyped=2,
    ):
        self.kw = dict(
            steps=steps, scale=scale, verbose=verbose, name=name, limit=limit, untyped=untyped
        )


def test_coerce_options_types():
    out = coerce_options(
        Opts,
        {
            "steps": "5",
            "scale": "0.5",
            "verbose": "yes",
            "name": "7",
            "limit": "none",
            "untyped": "9",
        },
    )
    assert out == {
        "steps": 5,
        "scale": 0.5,
        "verbose": True,
        "name": "7",
        "limit": None,
        "untyped": 9,
    }
    assert coerce_options(Opts, {"limit": "4"}) == {"limit": 4}
    assert coerce_options(Opts, {"verbose": "off"}) == {"verbose": False}
    # already-typed values pass (the runner re-coerces inside workers)
    assert coerce_options(Opts, {"steps": 5, "scale": 2}) == {"steps": 5, "scale": 2.0}


@pytest.mark.parametrize(
    "opts, match",
    [
        ({"steps": "five"}, r"steps='five'.*int"),
        ({"verbose": "maybe"}, r"verbose='maybe'.*bool"),
        ({"limit": "x"}, r"limit='x'"),
        (
            {"nope": "1"},
            r"no option 'nope'.*accepted options: limit, name, scale, steps, untyped, verbose",
        ),
    ],
)
def test_coerce_options_errors(opts, match):
    with pytest.raises(PolicyOptionError, match=match):
        coerce_options(Opts, opts)


def test_option_free_policy_rejects_options():
    with pytest.raises(PolicyOptionError, match="accepted options: none"):
        coerce_options(OraclePolicy, {"x": "1"})


def test_parse_agent_opts():
    assert parse_agent_opts(["a=1", "b=x=y", "a=2", "c="]) == {"a": "2", "b": "x=y", "c": ""}
    with pytest.raises(ValueError, match="'novalue'"):
        parse_agent_opts(["novalue"])
    with pytest.raises(ValueError):
        parse_agent_opts(["=3"])


# --------------------------------------------------------------------------- registry


def test_builtins_registered():
    names = list_policies()
    assert {"random", "forward", "oracle"} <= set(names)
    assert resolve_policy("oracle") is OraclePolicy and OraclePolicy.privileged
    assert isinstance(make_policy("forward", {"clearance": "0.6"}), ForwardPolicy)
    assert make_policy("forward", {"clearance": "0.6"}).clearance == 0.6


def _target(factory) -> str:
    return f"{factory.__module__}:{factory.__qualname__}"


def test_builtins_are_listed_and_each_resolves_to_its_table_entry():
    listed = list_policies()
    assert {n: listed[n] for n in reg.BUILTIN_POLICIES} == reg.BUILTIN_POLICIES
    assert {"random", "forward", "oracle", "cow", "vista"} <= set(reg.BUILTIN_POLICIES)
    for name, target in reg.BUILTIN_POLICIES.items():
        assert _target(resolve_policy(name)) == target


def test_builtins_are_imported_only_when_resolved():
    # a fresh interpreter: importing the registry imports none of the policies it lists
    code = (
        "import sys\n"
        "from vista_mani.agents import registry\n"
        "mods = {t.partition(':')[0] for t in registry.BUILTIN_POLICIES.values()}\n"
        "assert not mods & set(sys.modules), sorted(mods & set(sys.modules))\n"
        "registry.resolve_policy('cow')\n"
        "assert 'vista_mani.agents.nav.cow' in sys.modules\n"
        "assert 'vista_mani.agents.vista.agent' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_builtin_names_cannot_be_registered_to_another_class():
    from vista_mani.agents.nav.cow import CowPolicy

    with pytest.raises(ValueError, match="built-in"):

        @register_policy("cow")
        class NotCow(BasePolicy):
            pass

    assert resolve_policy("cow") is CowPolicy
    try:  # the built-in class itself may be registered under its own name
        assert register_policy("cow")(CowPolicy) is CowPolicy
        assert resolve_policy("cow") is CowPolicy
    finally:
        reg._REGISTRY.pop("cow", None)


def test_register_decorator_and_conflict():
    @register_policy("test-spin")
    class Spin(BasePolicy):
        def __init__(self, turns: int = 12):
            self.turns = turns

        def act(self, observation):
            return "RotateLeft"

    try:
        assert make_policy("test-spin", {"turns": "3"}).turns == 3
        assert list_policies()["test-spin"] == _target(Spin)
        assert resolve_policy("test-spin") is Spin

        with pytest.raises(ValueError, match="already registered"):

            @register_policy("test-spin")
            class Other(BasePolicy):
                pass

        with pytest.raises(ValueError):
            register_policy("bad:name")
    finally:
        reg._REGISTRY.pop("test-spin", None)


def test_module_class_path():
    p = make_policy("vista_mani.agents.baselines:RandomPolicy", {"include_stop": "false"})
    assert isinstance(p, RandomPolicy) and p.include_stop is False
    with pytest.raises(UnknownPolicyError, match="cannot import module 'no_such_mod'"):
        resolve_policy("no_such_mod:X")
    with pytest.raises(
        UnknownPolicyError, match="has no attribute 'Nope'.*known policies: .*oracle"
    ):
        resolve_policy("vista_mani.agents.baselines:Nope")


def test_unknown_name_lists_known():
    with pytest.raises(UnknownPolicyError) as ei:
        make_policy("does-not-exist")
    msg = str(ei.value)
    assert "does-not-exist" in msg and "forward, oracle, random" in msg


class _FakeEntryPoint:
    def __init__(self, name, value, obj=None, error=None):
        self.name, self.value, self.group = name, value, reg.ENTRY_POINT_GROUP
        self._obj, self._error = obj, error

    def load(self):
        if self._error:
            raise self._error
        return self._obj


class _FakeEntryPoints(list):
    def select(self, group):
        return [ep for ep in self if ep.group == group]


def test_entry_point(monkeypatch):
    mod = types.ModuleType("thirdparty_agents")

    class ThirdParty(BasePolicy):
        privileged = False

        def __init__(self, greedy: bool = False):
            self.greedy = greedy

        def act(self, observation):
            return 0

    mod.ThirdParty = ThirdParty
    monkeypatch.setitem(sys.modules, "thirdparty_agents", mod)
    eps = _FakeEntryPoints(
        [
            _FakeEntryPoint("third", "thirdparty_agents:ThirdParty", ThirdParty),
            _FakeEntryPoint("broken", "gone:Thing", error=ImportError("no module gone")),
        ]
    )
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda: eps)
    names = list_policies()
    assert names["third"] == "entry point thirdparty_agents:ThirdParty"
    p = make_policy("third", {"greedy": "true"})
    assert isinstance(p, ThirdParty) and p.greedy is True
    with pytest.raises(UnknownPolicyError, match="entry point 'gone:Thing'.*failed to load"):
        make_policy("broken")
    with pytest.raises(UnknownPolicyError, match="third"):  # listed among known names
        make_policy("fourth")


def test_factory_must_build_a_policy():
    mod = types.ModuleType("badfactory")
    mod.make = lambda: object()
    sys.modules["badfactory"] = mod
    try:
        with pytest.raises(TypeError, match="reset"):
            make_policy("badfactory:make")
    finally:
        del sys.modules["badfactory"]


# --------------------------------------------------------------------------- baselines


def _obs(depth_m, h=32, w=32, hfov=90.0):
    f = (w / 2) / np.tan(np.radians(hfov / 2))
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], np.float32)
    # OpenCV camera (x right, y down, z fwd) -> body (x fwd, y left, z up), camera 0.88 m high
    T = np.eye(4, dtype=np.float32)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[2, 3] = 0.88
    return {
        "rgb": np.zeros((h, w, 3), np.uint8),
        "depth": np.full((h, w), depth_m, np.float32),
        "intrinsics": K,
        "camera_pose": T,
    }


def test_forward_moves_when_clear_and_turns_when_blocked():
    p = ForwardPolicy()
    p.reset(task(seed=1))
    assert p.obstacle_ahead(_obs(0.3)) and not p.obstacle_ahead(_obs(3.0))
    assert p.act(_obs(3.0)) == actions.MOVE_AHEAD
    assert p.act(_obs(2.75)) == actions.MOVE_AHEAD
    turn = p.act(_obs(0.3))
    assert turn in (actions.ROTATE_LEFT, actions.ROTATE_RIGHT)
    assert p.act(_obs(0.3)) == turn  # keeps turning the same way
    assert p.act(_obs(3.0)) == actions.MOVE_AHEAD


def test_forward_detects_blocked_move():
    p = ForwardPolicy()
    p.reset(task(seed=2))
    assert p.act(_obs(2.0)) == actions.MOVE_AHEAD
    # MoveAhead did not change the view: blocked by something the camera cannot see
    assert p.act(_obs(2.0)) in (actions.ROTATE_LEFT, actions.ROTATE_RIGHT)


def test_forward_never_stops_and_is_seeded():
    def run(seed):
        p = ForwardPolicy()
        p.reset(task(seed=seed))
        return [p.act(_obs(0.2 if i % 3 == 0 else 2.0 + 0.1 * i)) for i in range(60)]

    a = run(5)
    assert actions.STOP not in a and a == run(5)
    assert any(run(s) != a for s in range(6, 12))


def test_forward_without_intrinsics_uses_center_depth():
    p = ForwardPolicy()
    p.reset(task())
    assert p.obstacle_ahead({"depth": np.full((16, 16), 0.3, np.float32)})
    assert not p.obstacle_ahead({"depth": np.full((16, 16), 2.0, np.float32)})


def test_oracle_follows_and_requires_privileged():
    p = OraclePolicy()
    p.reset(task())
    assert p.act({"oracle_action": np.int64(4)}) == 4
    with pytest.raises(KeyError, match="privileged=True"):
        p.act({"rgb": np.zeros((2, 2, 3))})


# --------------------------------------------------------------------------- grants and batching


def test_granted_keys_true_tuple_and_sensors():
    assert granted_keys("p", True) == (tuple(sorted(PRIVILEGED_KEYS)), ())
    assert granted_keys("p", False) == ((), ())
    assert granted_keys("p", ("target_mask", "agent_pose")) == (("agent_pose", "target_mask"), ())
    assert granted_keys("p", False, ("last_action_success", "gps_compass")) == (
        (),
        ("gps_compass", "last_action_success"),
    )
    assert set(SENSOR_KEYS) == {"gps_compass", "last_action_success"}


@pytest.mark.parametrize(
    "privileged, sensors, needle",
    [
        (
            ("agent_pos",),
            (),
            "policy p: privileged=('agent_pos',) names unknown keys ['agent_pos']",
        ),
        ("agent_pose", (), "policy p: privileged='agent_pose' must be a tuple of names"),
        (False, ("gps",), "policy p: sensors=('gps',) names unknown keys ['gps']"),
        (False, "gps_compass", "policy p: sensors='gps_compass' must be a tuple"),
    ],
)
def test_granted_keys_refuse_unknown_names(privileged, sensors, needle):
    with pytest.raises(PolicyGrantError) as e:
        granted_keys("p", privileged, sensors)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_policy_grants_follow_privileged_for():
    class Picky(BasePolicy):
        sensors = ("gps_compass",)

        @classmethod
        def privileged_for(cls, options):
            return ("agent_pose",) if options.get("pose") else False

    assert reg.policy_grants(Picky, {"pose": 1}) == (("agent_pose",), ("gps_compass",))
    assert reg.policy_grants(Picky, {}) == ((), ("gps_compass",))
    assert reg.policy_is_privileged(Picky, {"pose": 1}) is True
    assert reg.policy_grants(OraclePolicy) == (tuple(sorted(PRIVILEGED_KEYS)), ())


def test_batch_method_is_a_classmethod_or_nothing():
    class Batched(BasePolicy):
        @classmethod
        def act_batch(cls, policies, observations):
            return [p.act(o) for p, o in zip(policies, observations, strict=True)]

    class Static(Batched):
        act_batch = staticmethod(lambda policies, observations: ["Stop"] * len(observations))

    class Old(BasePolicy):
        def act_batch(self, observations):
            return []

    assert batch_method("b", Batched).__self__ is Batched
    assert batch_method("s", Static)([None], [{}]) == ["Stop"]
    assert batch_method("f", ForwardPolicy) is None
    with pytest.raises(PolicyGrantError, match="policy old: act_batch=.* must be a classmethod"):
        batch_method("old", Old)
