"""Policies and the plug-in API: :class:`TaskSpec`, :class:`Policy`, :class:`BasePolicy`, the registry.

See :mod:`vista_mani.agents.api` for the contract and :mod:`vista_mani.agents.registry` for how a
policy is found (registered name, ``module:Class``, entry point group ``vista_mani.agents``).
"""

from vista_mani.agents.api import (
    ACTION_NAMES,
    PRIVILEGED_KEYS,
    BasePolicy,
    Policy,
    PolicyOptionError,
    TaskSpec,
    action_to_index,
    coerce_options,
    parse_agent_opts,
)
from vista_mani.agents.registry import (
    ENTRY_POINT_GROUP,
    UnknownPolicyError,
    list_policies,
    make_policy,
    policy_is_privileged,
    register_policy,
    resolve_policy,
)

__all__ = [
    "ACTION_NAMES",
    "ENTRY_POINT_GROUP",
    "PRIVILEGED_KEYS",
    "BasePolicy",
    "Policy",
    "PolicyOptionError",
    "TaskSpec",
    "UnknownPolicyError",
    "action_to_index",
    "coerce_options",
    "list_policies",
    "make_policy",
    "parse_agent_opts",
    "policy_is_privileged",
    "register_policy",
    "resolve_policy",
]
