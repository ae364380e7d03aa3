"""Batched driving (``vista-mani eval --batch-size N``): N episode slots in lockstep in one process.

Each slot is an :class:`~vista_mani.eval.run.loop.EpisodeRunner` with its own policy object (the
batched policy contract is in :mod:`vista_mani.agents.api`). Per round :meth:`BatchDriver.round`
asks every running slot for its observation, gets the actions (one ``act_batch(policies,
observations)`` call when the policy class has it, else ``act`` per slot), steps the envs and hands
back the records of the episodes that ended; a free slot takes the next episode of the worker's
schedule (:meth:`BatchDriver.start`). A slot's episode goes exactly as it would alone, so its record
is the unbatched one (only ``wall_time_s`` differs: the slot shares the process with the others).

The envs: without CUDA each slot has its own env (``num_envs=1``, :class:`OwnEnvs`); when SAPIEN
finds CUDA (and the env is a vista-mani one) one env with ``num_envs=N`` holds the slots as
ManiSkill GPU sub-scenes (:class:`SharedEnv`; untested: no machine here has CUDA).

Failures: an exception in ``act_batch`` (or a wrong number of actions) ends every episode of that
batch as an error; an exception in one slot's ``act``, ``reset`` or env step ends that slot's
episode only, as without batching.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

from vista_mani.agents.api import batch_method
from vista_mani.eval.run.config import WorkerSetup
from vista_mani.eval.run.loop import EpisodeRunner, Progress, short_traceback
from vista_mani.eval.run.records import EpisodeRecord
from vista_mani.eval.run.schedule import Job


class OwnEnvs:
    """Every slot steps its own env (the CPU path: N envs of ``num_envs=1`` in this process)."""

    def views(self, n: int) -> list[Any]:
        return [None] * n  # each runner makes its own env

    def step(self, runners: Sequence[EpisodeRunner], actions: dict[int, int]) -> None:
        for slot, idx in actions.items():
            runners[slot].step_env(idx)

    def close(self) -> None:
        pass


class _SubEnv:
    """Slot ``i``'s view of a :class:`SharedEnv`: ``reset`` resets sub-env ``i`` only."""

    def __init__(self, shared: SharedEnv, i: int) -> None:
        self.shared, self.i = shared, i

    def reset(self, seed: int, options: dict) -> tuple[Any, dict]:
        import torch

        env = self.shared.env
        obs, info = env.reset(
            seed=[seed],
            options={"env_idx": torch.tensor([self.i]), "episode": [options["episode"]]},
        )
        return obs, self.shared.slice_info(info, self.i)

    def step(self, idx: int) -> Any:
        raise RuntimeError("a sub-env steps with its batch (SharedEnv.step)")

    def close(self) -> None:
        pass


class SharedEnv:
    """One env with ``num_envs=N``: slot ``i`` is sub-env ``i`` (ManiSkill GPU sub-scenes).

    UNTESTED (no CUDA machine here). It needs of the env: ``reset(seed=[s], options={"env_idx":
    tensor([i]), "episode": [ep]})`` resets sub-env ``i`` alone to ``ep``; a step takes one action
    per sub-env; ``episode_states[i].stopped`` makes a step leave sub-env ``i`` alone (how the
    vista-mani envs treat a stopped agent). Sub-envs with no action this round (an invalid action,
    no episode) are held that way for the step, so they do not move; their observation is not
    read."""

    def __init__(self, setup: WorkerSetup, n: int) -> None:
        import gymnasium as gym

        import vista_mani.envs  # noqa: F401  (registers the environments)

        self.n = n
        self.env = gym.make(
            setup.env_id,
            num_envs=n,
            preset=setup.preset_name,
            split=setup.split,
            privileged=setup.privileged,
            width=setup.width,
            height=setup.height,
            **({"episodes": list(setup.env_episodes)} if setup.env_episodes else {}),
        )

    def views(self, n: int) -> list[Any]:
        return [_SubEnv(self, i) for i in range(n)]

    def slice_info(self, info: dict, i: int) -> dict:
        out = {}
        for k, v in info.items():
            shape = getattr(v, "shape", ())
            out[k] = v[i] if len(shape) and shape[0] == self.n else v
        return out

    def step(self, runners: Sequence[EpisodeRunner], actions: dict[int, int]) -> None:
        import torch

        from vista_mani.envs.actions import STOP

        states = self.env.unwrapped.episode_states
        held = [i for i in range(self.n) if i not in actions]
        saved = [(states[i].stopped, states[i].action_success) for i in held]
        for i in held:
            states[i].stopped = True
        acts = torch.tensor([actions.get(i, STOP) for i in range(self.n)])
        try:
            obs, _, _, _, info = self.env.step(acts)
        except Exception as e:
            for slot in actions:
                runners[slot].stepped(None, None, e)
            return
        finally:
            for i, (stopped, ok) in zip(held, saved, strict=True):
                states[i].stopped, states[i].action_success = stopped, ok
        for slot in actions:
            runners[slot].stepped(obs, self.slice_info(info, slot))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.env.close()


def pick_envs(setup: WorkerSetup, n: int) -> OwnEnvs | SharedEnv:
    """:class:`SharedEnv` for a vista-mani env when SAPIEN finds CUDA, else :class:`OwnEnvs`."""
    if n > 1 and ":" not in setup.env_id:
        try:
            from vista_mani.envs.tasks.object_nav import sapien_cuda_available
        except ImportError:
            return OwnEnvs()
        if sapien_cuda_available():
            return SharedEnv(setup, n)
    return OwnEnvs()


class BatchDriver:
    """N episode slots of one worker in lockstep; see the module docstring.

    ``progresses``: one :class:`~vista_mani.eval.run.loop.Progress` per slot (or None)."""

    def __init__(
        self,
        setup: WorkerSetup,
        n: int,
        in_worker: bool = False,
        progresses: Sequence[Progress | None] | None = None,
        envs: OwnEnvs | SharedEnv | None = None,
    ) -> None:
        self.envs = envs if envs is not None else pick_envs(setup, n)
        views = self.envs.views(n)
        progresses = list(progresses) if progresses is not None else [None] * n
        self.runners: list[EpisodeRunner] = []
        try:
            for i in range(n):
                self.runners.append(
                    EpisodeRunner(setup, in_worker, progresses[i], env=views[i], env_index=i)
                )
        except BaseException:
            self.close()
            raise
        self.act_batch = batch_method(setup.agent, type(self.runners[0].policy))
        self._catch = self.runners[0]._catch
        self.jobs: dict[int, Job] = {}
        """The episode each busy slot runs."""
        self._abandoned: list[EpisodeRecord] = []
        """Records of episodes whose start failed in the bookkeeping (handed out next round)."""

    def close(self) -> None:
        for r in self.runners:
            r.close()
        self.envs.close()

    def free_slot(self) -> int | None:
        """A slot without an episode, or None when all are busy."""
        return next((i for i in range(len(self.runners)) if i not in self.jobs), None)

    def idle(self) -> bool:
        return not self.jobs

    def start(self, job: Job) -> None:
        """Begin ``job`` = (episode index, episode) in a free slot."""
        slot = self.free_slot()
        if slot is None:
            raise RuntimeError("BatchDriver.start: every slot is busy")
        self.jobs[slot] = job
        index, ep = job
        try:
            self.runners[slot].begin(ep, index)
        except self._catch as e:
            self._abandoned.append(self._abandon(slot, e))

    def _abandon(self, slot: int, e: BaseException) -> EpisodeRecord:
        index, ep = self.jobs.pop(slot)
        return self.runners[slot].abandon(ep, index, e)

    def round(self) -> list[EpisodeRecord]:
        """One step of every running slot; the records of the episodes that ended (any order)."""
        done, self._abandoned = self._abandoned, []
        acting: dict[int, dict] = {}
        for slot in sorted(self.jobs):
            try:
                obs = self.runners[slot].observation()
            except self._catch as e:
                done.append(self._abandon(slot, e))
                continue
            if obs is not None:
                acting[slot] = obs
        actions = self._actions(acting)
        env_actions: dict[int, int] = {}
        for slot, action in actions.items():
            try:
                idx = self.runners[slot].decide(action)
            except self._catch as e:
                done.append(self._abandon(slot, e))
                continue
            if idx is not None:
                env_actions[slot] = idx
        if env_actions:
            try:
                self.envs.step(self.runners, env_actions)
            except self._catch as e:  # the bookkeeping of a step: every stepped slot's episode
                done.extend(self._abandon(slot, e) for slot in env_actions if slot in self.jobs)
        for slot in sorted(self.jobs):
            r = self.runners[slot]
            if r.running:  # (one at the step limit ends at its next observation)
                continue
            index, ep = self.jobs.pop(slot)
            try:
                done.append(r.finish())
            except self._catch as e:
                done.append(r.abandon(ep, index, e))
        return done

    def _actions(self, acting: dict[int, dict]) -> dict[int, Any]:
        """{slot: action} of the slots that gave one (a slot whose policy raised has ended)."""
        if not acting:
            return {}
        slots = list(acting)
        if self.act_batch is not None:
            policies = [self.runners[s].policy for s in slots]
            try:
                actions = list(self.act_batch(policies, [acting[s] for s in slots]))
                if len(actions) != len(slots):
                    raise ValueError(
                        f"returned {len(actions)} actions for {len(slots)} observations"
                    )
            except self._catch as e:
                msg = f"policy.act_batch ({len(slots)} slots) raised: " + short_traceback(e)
                for s in slots:
                    self.runners[s].fail(msg)
                return {}
            return dict(zip(slots, actions, strict=True))
        out = {}
        for s in slots:
            try:
                out[s] = self.runners[s].policy.act(acting[s])
            except self._catch as e:
                self.runners[s].fail("policy.act raised: " + short_traceback(e))
        return out
