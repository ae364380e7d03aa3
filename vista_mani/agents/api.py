"""The policy plug-in API: what the evaluation runner tells a policy, and what it expects back.

A policy is any object with

- ``privileged: bool | tuple[str, ...]`` (class attribute, default ``False``): the privileged
  observations it needs (true pose ``agent_pose``, ``segmentation``, ``target_mask``, the
  shortest-path follower's ``oracle_action``; :data:`PRIVILEGED_KEYS`). ``True`` grants all of them,
  a tuple only those (``("agent_pose",)``). The runner then creates the environment with
  ``privileged=True``, every record it writes says ``"privileged": true`` and lists the granted keys
  in ``privileged_keys``. Keys not granted are removed from the observation.
- ``sensors: tuple[str, ...]`` (class attribute, default ``()``): the extra non-privileged sensors it
  opts into, from :data:`SENSOR_KEYS`: ``gps_compass`` (float32 [x, y, heading_rad] relative to the
  episode's start pose, habitat's convention: x forward, y left) and ``last_action_success`` (bool).
  Records list them in ``sensors``. An unknown name in either attribute stops the run before it
  starts (:func:`granted_keys`).
- ``reset(task: TaskSpec) -> None``, called before every episode. It must reset *all* episode state,
  including the policy's own random generator (seed it from ``task.seed``), so that an episode's result
  does not depend on which episodes the same object ran before it (the runner reuses one policy object
  per episode slot).
- ``act(observation: dict) -> int | str``: the next action, as an index into
  :data:`vista_mani.envs.actions.ACTIONS` or as its name (``"MoveAhead"``, ``"RotateLeft"``,
  ``"RotateRight"``, ``"LookUp"``, ``"LookDown"``, ``"Stop"``). Anything else (``None``, an unknown name
  or index, a float) is an *invalid action*: the runner counts the step, sends nothing to the
  environment, records it in ``invalid_actions`` and carries on. An exception ends the episode with
  ``termination: "error"``; the evaluation goes on with the next episode.
- optionally the classmethod (or staticmethod) ``act_batch(policies, observations) -> list[action]``,
  for policies that batch model inference (see *Batched driving*).

The observation (numpy, unbatched) holds ``rgb`` uint8 (H, W, 3), ``depth`` float32 (H, W) metres
(0 = nothing in range), ``intrinsics`` (3, 3), ``camera_pose`` (4, 4) camera -> body frame, ``horizon``
(degrees, positive = looking down), ``instruction`` (str) on language tasks, the opted-in
:data:`SENSOR_KEYS` and the granted :data:`PRIVILEGED_KEYS` (``segmentation`` int32 instance index + 1,
``target_mask`` bool, ``agent_pose`` [x, y, z, yaw_deg, horizon_deg], ``oracle_action`` int).

Batched driving (``vista-mani eval --batch-size N``): each worker runs N episode *slots* in lockstep,
each slot with its own policy object built from the same factory and options, reset with
``reset(task)`` when the slot takes its next episode, exactly as without batching; so a policy's
per-episode state stays in its object and an existing policy needs no change. Per round the runner
gathers the observations of the slots whose episode is running. Without ``act_batch`` each slot's
object gets ``act(observation)``. With it, ``type(policy).act_batch(policies, observations)`` is
called once: ``policies[i]`` is the object of the slot that ``observations[i]`` belongs to (the same
object, in the same slot, for the whole episode) and it returns one action per observation. So
that the objects of one worker can share one model, build the model once per process (e.g. a cache
keyed by the options). An exception in ``act_batch`` (or a wrong number of actions) ends every
episode of that batch with ``termination: "error"``. ``act_batch`` must give each slot the action
``act`` would give, so that records do not depend on the batch size; ``--batch-size 1`` (the
default) never calls it. A plain instance method ``act_batch(self, observations)`` is refused.

Options: a policy takes its options as keyword arguments of its constructor. On the command line they
arrive as strings (``--agent-opt key=value``, repeatable); :func:`coerce_options` converts each one to
the type of the constructor parameter (from its annotation, else from its default): ``int``,
``float``, ``bool`` (``1/0, true/false, yes/no, on/off``), ``str``, and ``X | None`` (``none`` /
``null`` give ``None``). An unknown option or a value that does not convert raises
:class:`PolicyOptionError` naming the option, the value and the accepted options.

Minimal third-party policy::

    from vista_mani.agents import BasePolicy, register_policy

    @register_policy("spin")
    class Spin(BasePolicy):
        def __init__(self, turns: int = 12):
            self.turns = turns

        def reset(self, task):
            super().reset(task)
            self.t = 0

        def act(self, observation):
            self.t += 1
            return "Stop" if self.t > self.turns else "RotateLeft"

It can also be named without registering, as ``--agent mypkg.policies:Spin``, or exposed by a package
through the entry-point group ``vista_mani.agents`` (see :mod:`vista_mani.agents.registry`).
"""

from __future__ import annotations

import inspect
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from vista_mani.envs.actions import ACTIONS

Action = int | str

#: Observation keys only a privileged policy may see (``privileged = True`` or a tuple of them).
PRIVILEGED_KEYS: tuple[str, ...] = ("segmentation", "target_mask", "agent_pose", "oracle_action")

#: Non-privileged sensors a policy opts into one by one (``sensors = ("gps_compass",)``).
SENSOR_KEYS: tuple[str, ...] = ("gps_compass", "last_action_success")

#: The RoboTHOR action names in index order: the environment's own table
#: (:data:`vista_mani.envs.actions.ACTIONS`, the one definition), under the plug-in API's name.
ACTION_NAMES: tuple[str, ...] = ACTIONS


@dataclass(frozen=True)
class TaskSpec:
    """The public description of one episode, handed to :meth:`Policy.reset`.

    Holds no privileged information: no target position, no instance id, no shortest path, no start
    pose. Fields:

    - ``task``: task name, ``"objectnav"``.
    - ``target_category``: the RoboTHOR category to find, e.g. ``"Mug"``.
    - ``instruction``: free-text description of the target (language tasks), or ``None``.
    - ``preset``: the frozen preset as a dict (name, width, height, vfov_deg, max_steps, ...).
    - ``episode_id``: the episode's id, for logging.
    - ``action_names``: the action names in index order.
    - ``seed``: the seed for the policy's own random generator; stable per (base seed, episode id).
    """

    task: str
    target_category: str
    instruction: str | None
    preset: Mapping[str, Any]
    episode_id: str
    action_names: tuple[str, ...] = ACTION_NAMES
    seed: int = 0

    @property
    def max_steps(self) -> int | None:
        """The preset's step budget (``None`` if the preset does not say)."""
        v = self.preset.get("max_steps")
        return None if v is None else int(v)


@runtime_checkable
class Policy(Protocol):
    """What the runner needs from a policy (see the module docstring for the contract)."""

    privileged: bool | tuple[str, ...]

    def reset(self, task: TaskSpec) -> None: ...

    def act(self, observation: dict) -> Action: ...


class BasePolicy:
    """Convenience base class: stores the task and gives a seeded ``self.rng``.

    Subclasses override :meth:`act` (and :meth:`reset`, calling ``super().reset(task)`` first); a
    subclass that batches inference adds the classmethod ``act_batch`` (module docstring).
    """

    privileged: bool | tuple[str, ...] = False
    sensors: tuple[str, ...] = ()

    def __init__(self, **options: Any) -> None:
        if options:
            raise PolicyOptionError(
                f"{type(self).__name__} takes no options, got {sorted(options)}"
            )

    def reset(self, task: TaskSpec) -> None:
        self.task = task
        self.rng = np.random.default_rng(task.seed)

    def act(self, observation: dict) -> Action:  # pragma: no cover - abstract
        raise NotImplementedError


class PolicyGrantError(ValueError):
    """A policy's ``privileged`` / ``sensors`` / ``act_batch`` declaration is not valid; the message
    names the policy, the attribute and the value."""


def _names(what: str, value: Any, attr: str, known: tuple[str, ...]) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise PolicyGrantError(
            f"policy {what}: {attr}={value!r} must be a tuple of names from {list(known)}"
        )
    unknown = [v for v in value if v not in known]
    if unknown:
        raise PolicyGrantError(
            f"policy {what}: {attr}={tuple(value)!r} names unknown keys {unknown}; known: "
            f"{list(known)}"
        )
    return tuple(sorted(set(value)))


def granted_keys(
    what: str, privileged: Any, sensors: Any = ()
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(privileged keys, sensors) a policy's declarations grant, each sorted; ``what`` names the
    policy in the :class:`PolicyGrantError` an unknown name or a wrong type raises."""
    if isinstance(privileged, bool | np.bool_):
        keys = tuple(sorted(PRIVILEGED_KEYS)) if privileged else ()
    else:
        keys = _names(what, privileged, "privileged", PRIVILEGED_KEYS)
    return keys, _names(what, sensors, "sensors", SENSOR_KEYS)


def batch_method(what: str, cls: Any) -> Any:
    """The class's batched ``act_batch(policies, observations)``, or None when it has none.

    Refuses (:class:`PolicyGrantError`) an ``act_batch`` that is a plain instance method: called on
    the class, it would get the list of policies as ``self``."""
    for klass in getattr(cls, "__mro__", ()):
        if "act_batch" in vars(klass):
            raw = vars(klass)["act_batch"]
            if not isinstance(raw, classmethod | staticmethod):
                raise PolicyGrantError(
                    f"policy {what}: act_batch={raw!r} must be a classmethod act_batch(cls, "
                    "policies, observations) (one policy object per batch slot)"
                )
            return cls.act_batch
    return None


def action_to_index(action: Any) -> int | None:
    """The index of a valid action, ``None`` for an invalid one (never raises).

    Valid: an ``int`` (or numpy integer, or one-element integer array) in ``range(6)``, or one of
    :data:`ACTION_NAMES` (exact spelling). Invalid: ``None``, bools, floats, other names, anything else.
    """
    if isinstance(action, np.ndarray):
        if action.size != 1:
            return None
        action = action.reshape(-1)[0]
    if isinstance(action, bool | np.bool_) or action is None:
        return None
    if isinstance(action, str | np.str_):
        s = str(action)
        return ACTION_NAMES.index(s) if s in ACTION_NAMES else None
    if isinstance(action, int | np.integer):
        i = int(action)
        return i if 0 <= i < len(ACTION_NAMES) else None
    return None


class PolicyOptionError(ValueError):
    """A policy option is unknown or its value does not convert; the message names both."""


# --------------------------------------------------------------------------- option coercion

_TRUE = {"1", "true", "yes", "on", "y", "t"}
_FALSE = {"0", "false", "no", "off", "n", "f"}
_NONE = {"none", "null"}


def _convert(name: str, value: Any, typ: Any) -> Any:
    """Convert ``value`` (usually a string) to ``typ``; raise PolicyOptionError otherwise."""
    if typ is inspect.Parameter.empty or typ is Any or typ is None:
        return value
    origin = typing.get_origin(typ)
    if origin is typing.Union or (hasattr(types, "UnionType") and origin is types.UnionType):
        args = typing.get_args(typ)
        if type(None) in args and isinstance(value, str) and value.strip().lower() in _NONE:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(name, value, a)
            except PolicyOptionError as e:
                errors.append(str(e))
        raise PolicyOptionError(f"option {name}={value!r}: does not convert to {typ}")
    if origin is typing.Literal:
        allowed = typing.get_args(typ)
        for a in allowed:
            if str(a) == str(value):
                return a
        raise PolicyOptionError(f"option {name}={value!r}: must be one of {list(allowed)}")
    if not isinstance(value, str):
        if typ is float and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(typ, type) and isinstance(value, typ):
            return value
        raise PolicyOptionError(
            f"option {name}={value!r}: expected {getattr(typ, '__name__', typ)}"
        )
    s = value.strip()
    try:
        if typ is bool:
            if s.lower() in _TRUE:
                return True
            if s.lower() in _FALSE:
                return False
            raise ValueError
        if typ is int:
            return int(s)
        if typ is float:
            return float(s)
        if typ is str:
            return value
    except ValueError:
        raise PolicyOptionError(
            f"option {name}={value!r}: expected {typ.__name__}"
            + (" (true/false)" if typ is bool else "")
        ) from None
    raise PolicyOptionError(
        f"option {name}: type {typ} cannot be set from the command line; use int, float, bool or str"
    )


def coerce_options(factory: Any, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Check ``options`` against ``factory``'s constructor and convert string values to its types.

    ``factory`` is a policy class (its ``__init__`` is inspected) or any callable. A constructor with
    ``**kwargs`` accepts unknown names (values stay as given). Raises :class:`PolicyOptionError`.
    """
    options = dict(options or {})
    target = factory.__init__ if isinstance(factory, type) else factory
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return options
    try:
        hints = typing.get_type_hints(target)
    except Exception:
        hints = {}
    params = {
        n: p
        for n, p in sig.parameters.items()
        if n != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }
    var_kw = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
    name = getattr(factory, "__name__", repr(factory))
    out: dict[str, Any] = {}
    for key, value in options.items():
        if key not in params:
            if var_kw and not (
                isinstance(factory, type) and factory.__init__ is BasePolicy.__init__
            ):
                out[key] = value
                continue
            accepted = ", ".join(sorted(params)) or "none"
            raise PolicyOptionError(
                f"policy {name} has no option {key!r} (value {value!r}); accepted options: {accepted}"
            )
        p = params[key]
        typ = hints.get(key, p.annotation)
        if (typ is inspect.Parameter.empty or isinstance(typ, str)) and p.default not in (
            inspect.Parameter.empty,
            None,
        ):
            typ = type(p.default)
        if isinstance(typ, str):  # unresolvable string annotation
            typ = inspect.Parameter.empty
        out[key] = _convert(key, value, typ)
    return out


def parse_agent_opts(items: Sequence[str] | None) -> dict[str, str]:
    """Parse repeated ``key=value`` strings (``--agent-opt``) into a dict; the last one wins.

    Raises ``ValueError`` naming the item when it has no ``=`` or an empty key.
    """
    out: dict[str, str] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--agent-opt {item!r}: expected key=value")
        out[key.strip()] = value
    return out
