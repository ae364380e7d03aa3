"""Finding policies by name, so that third-party packages plug in without editing vista-mani.

A policy spec (``--agent``) is resolved in this order:

1. a built-in name of :data:`BUILTIN_POLICIES` (a static table of ``"module:Class"`` strings, imported
   only when asked for, so nothing this module lists imports it back), or a name a third party
   registered with :func:`register_policy`;
2. ``module.path:ClassName`` (or ``module.path:factory``), imported with :mod:`importlib`;
3. an entry point named ``spec`` in the group ``vista_mani.agents`` of any installed distribution,
   e.g. in the third party's ``pyproject.toml``::

       [project.entry-points."vista_mani.agents"]
       my-agent = "my_pkg.agent:MyPolicy"

A factory is a class (or any callable) whose keyword arguments are the policy's options.
Unknown names raise :class:`UnknownPolicyError`, which lists every known name.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable, Mapping
from typing import Any

from vista_mani.agents.api import coerce_options, granted_keys

ENTRY_POINT_GROUP = "vista_mani.agents"

BUILTIN_POLICIES: dict[str, str] = {
    "random": "vista_mani.agents.baselines:RandomPolicy",
    "forward": "vista_mani.agents.baselines:ForwardPolicy",
    "oracle": "vista_mani.agents.baselines:OraclePolicy",
    "cow": "vista_mani.agents.nav.cow:CowPolicy",
    "vista": "vista_mani.agents.vista.agent:VistaPolicy",
}
"""The project's policies by name; resolved with :mod:`importlib` on first use."""

_REGISTRY: dict[str, Any] = {}


class UnknownPolicyError(LookupError):
    """A policy spec matches no registered name, ``module:Class`` path or entry point."""


def register_policy(name: str) -> Callable[[Any], Any]:
    """Class decorator: make ``name`` resolve to the decorated policy class (or factory).

    Registering the same name twice with a different object raises ``ValueError``.
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"policy name must be a non-empty string without ':', got {name!r}")

    def deco(factory: Any) -> Any:
        if name in BUILTIN_POLICIES and _qualname(factory) != BUILTIN_POLICIES[name]:
            raise ValueError(f"policy name {name!r} is a built-in ({BUILTIN_POLICIES[name]})")
        old = _REGISTRY.get(name)
        if old is not None and old is not factory and _qualname(old) != _qualname(factory):
            raise ValueError(f"policy name {name!r} is already registered to {_qualname(old)}")
        _REGISTRY[name] = factory
        return factory

    return deco


def _qualname(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}:{getattr(obj, '__qualname__', repr(obj))}"


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    eps = importlib.metadata.entry_points()
    if hasattr(eps, "select"):
        selected = eps.select(group=ENTRY_POINT_GROUP)
    else:  # pragma: no cover - python < 3.10 dict interface
        selected = eps.get(ENTRY_POINT_GROUP, [])
    return {ep.name: ep for ep in selected}


def list_policies() -> dict[str, str]:
    """{name: "module:Qualname" or "entry point <value>"} for registered names and entry points."""
    out = dict(BUILTIN_POLICIES)
    out.update({n: _qualname(f) for n, f in _REGISTRY.items()})
    try:
        for n, ep in _entry_points().items():
            out.setdefault(n, f"entry point {ep.value}")
    except Exception:  # a broken installed distribution must not hide the built-ins
        pass
    return dict(sorted(out.items()))


def _known_names() -> str:
    return ", ".join(list_policies()) or "none"


def _import_attr(target: str, spec: str) -> Any:
    """Import ``module.path:attr`` (``spec`` is what the user asked for, named in errors)."""
    mod_name, _, attr = target.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise UnknownPolicyError(
            f"policy {spec!r}: cannot import module {mod_name!r} ({e}); "
            f"known policies: {_known_names()}"
        ) from e
    obj: Any = mod
    for part in attr.split("."):
        if not part or not hasattr(obj, part):
            raise UnknownPolicyError(
                f"policy {spec!r}: module {mod_name!r} has no attribute {attr!r}; "
                f"known policies: {_known_names()}"
            )
        obj = getattr(obj, part)
    if not callable(obj):
        raise UnknownPolicyError(f"policy {spec!r}: {attr!r} is not a class or callable")
    return obj


def resolve_policy(spec: str) -> Any:
    """The policy class / factory for ``spec`` (registered name, ``module:attr`` or entry point).

    Does not instantiate it, so the caller can read ``privileged`` and check options cheaply.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise UnknownPolicyError(f"empty policy spec; known policies: {_known_names()}")
    spec = spec.strip()
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if spec in BUILTIN_POLICIES:
        return _import_attr(BUILTIN_POLICIES[spec], spec)
    if ":" in spec:
        return _import_attr(spec, spec)
    eps = _entry_points()
    if spec in eps:
        try:
            return eps[spec].load()
        except Exception as e:
            raise UnknownPolicyError(
                f"policy {spec!r}: entry point {eps[spec].value!r} in group "
                f"{ENTRY_POINT_GROUP!r} failed to load: {type(e).__name__}: {e}"
            ) from e
    raise UnknownPolicyError(
        f"unknown policy {spec!r}; known policies: {_known_names()} "
        f"(or give module.path:ClassName, or install a package with a {ENTRY_POINT_GROUP!r} "
        "entry point)"
    )


def policy_grants(
    factory: Any, options: Mapping[str, Any] | None = None, what: str | None = None
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(privileged keys, sensors) the policy built by ``factory`` with ``options`` is granted, each
    sorted (:func:`vista_mani.agents.api.granted_keys`; ``what`` names the policy in its errors).

    A factory whose ``privileged`` depends on its options (the frontier agent with ``localizer=gt``)
    defines a classmethod ``privileged_for(options) -> bool | tuple[str, ...]``; otherwise its
    ``privileged`` attribute counts (``False`` if it declares none). ``sensors`` is its attribute.
    """
    fn = getattr(factory, "privileged_for", None)
    privileged = fn(dict(options or {})) if callable(fn) else getattr(factory, "privileged", False)
    name = what or getattr(factory, "__name__", repr(factory))
    return granted_keys(name, privileged, getattr(factory, "sensors", ()))


def policy_is_privileged(factory: Any, options: Mapping[str, Any] | None = None) -> bool:
    """Whether the policy built by ``factory`` with ``options`` sees any privileged observation
    (:func:`policy_grants`)."""
    return bool(policy_grants(factory, options)[0])


def make_policy(spec: str, options: Mapping[str, Any] | None = None) -> Any:
    """Resolve ``spec``, convert ``options`` (strings from ``--agent-opt``) and build the policy.

    Raises :class:`UnknownPolicyError` for an unknown spec and
    :class:`vista_mani.agents.api.PolicyOptionError` for a bad option. The returned object must have
    ``reset`` and ``act`` (checked here).
    """
    factory = resolve_policy(spec)
    kwargs = coerce_options(factory, options)
    policy = factory(**kwargs)
    for meth in ("reset", "act"):
        if not callable(getattr(policy, meth, None)):
            raise TypeError(
                f"policy {spec!r} built an object without a {meth}() method: {policy!r}"
            )
    return policy
