"""Batched driving (``vista-mani eval --batch-size N``): N episode slots in lockstep in one process.

Each slot is an :class:`~vista_mani.eval.run.loop.EpisodeRunner` with its own policy object (the
batched policy contract is in :mod:`vista_mani.agents.api`). Per round :meth:`BatchDriver.round`
asks every running slot for its observation, gets the actions (one ``act_batch(policies,
observations)`` call when the policy class has it, else ``act`` per slot), steps the envs and hands
back the records of the episodes that ended; a free slot takes the next episode of the worker's
schedule (:meth:`BatchDriver.start`), which begins at the next round's start, together with the
others started since. A slot's episode goes exactly as it would alone, so its record is the
unbatched one (only ``wall_time_s`` differs: the slot shares the process with the others).

The envs: without CUDA each slot has its own env (``num_envs=1``, :class:`OwnEnvs`); when SAPIEN
finds CUDA (and the env is a vista-mani one) one env with ``num_envs=N`` holds the slots as
ManiSkill GPU sub-scenes (:class:`SharedEnv`, run only through a stand-in so far: no machine here
has CUDA). Its episodes start in waves, one full reset for up to N jobs, since a partial reset
cannot change a sub-scene's apartment (see :class:`SharedEnv`).

Failures: an exception in ``act_batch`` (or a wrong number of actions) ends every episode of that
batch as an error; an exception in one slot's ``act``, ``reset`` or env step ends that slot's
episode only, as without batching.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from typing import Any

from vista_mani.agents.api import batch_method
from vista_mani.eval.run.config import WorkerSetup, episode_seed
from vista_mani.eval.run.loop import EpisodeRunner, Progress, make_env, short_traceback
from vista_mani.eval.run.records import EpisodeRecord
from vista_mani.eval.run.schedule import Job


class OwnEnvs:
    """Every slot steps its own env (the CPU path: N envs of ``num_envs=1`` in this process)."""

    waves = False
    """A free slot takes an episode at once (each slot resets its own env)."""

    def views(self, n: int) -> list[Any]:
        return [None] * n  # each runner makes its own env

    def begin(self, starting: dict[int, Job]) -> None:
        pass  # each runner resets its own env in EpisodeRunner.begin

    def step(self, runners: Sequence[EpisodeRunner], actions: dict[int, int]) -> None:
        for slot, idx in actions.items():
            runners[slot].step_env(idx)

    def close(self) -> None:
        pass


def to_host(tree: Any) -> Any:
    """Tensors (on the GPU too) as numpy arrays, nested dicts kept: the batch's one device ->
    host copy per reset or step, which every slot then reads its row of."""
    if isinstance(tree, Mapping):
        return {k: to_host(v) for k, v in tree.items()}
    if hasattr(tree, "detach") and hasattr(tree, "cpu"):
        return tree.detach().cpu().numpy()
    return tree


class _SubEnv:
    """Slot ``i``'s view of a :class:`SharedEnv`: ``reset`` hands out sub-env ``i``'s part of the
    wave's reset (:meth:`SharedEnv.begin`), which already put the slot's episode there."""

    def __init__(self, shared: SharedEnv, i: int) -> None:
        self.shared, self.i = shared, i

    def reset(self, seed: int, options: dict) -> tuple[Any, dict]:
        ep, result = self.shared.wave.pop(self.i, (None, None))
        if ep is None or options.get("episode") is not ep:
            raise RuntimeError(f"sub-env {self.i} was not reset to this episode (SharedEnv.begin)")
        if isinstance(result, BaseException):
            raise result
        obs, info = result
        return obs, self.shared.slice_info(info, self.i)

    def step(self, idx: int) -> Any:
        raise RuntimeError("a sub-env steps with its batch (SharedEnv.step)")

    def close(self) -> None:
        pass


class SharedEnv:
    """One env with ``num_envs=N``: slot ``i`` is sub-env ``i`` (ManiSkill GPU sub-scenes).

    Episodes start in waves (:attr:`waves`): a partial reset cannot rebuild one sub-scene (the
    vista-mani envs refuse an episode in another apartment than the sub-env has), so a slot that
    frees up waits until every slot is free; then one full reset (``seed``: one per sub-env,
    ``options["episode"]``: one per sub-env) starts the next up to N jobs, reconfiguring when the
    scenes change (the scene scheduler hands out jobs scene by scene, so a wave mostly holds one
    or two scenes). A sub-env without a job in the wave replays the wave's first episode, held
    still. Each episode thus starts from the state it has alone and the sub-envs never interact:
    its record does not depend on the batching. The price: a wave lasts as long as its longest
    episode (the alternative, giving a freed slot a job in its sub-env's scene, needs the caller
    to pick jobs by slot).

    UNTESTED on a GPU (no CUDA machine here; tests/test_gpu_batch_paths.py drives it through a
    stand-in). It needs of the env: a full ``reset(seed=[s_0..s_N-1], options={"episode":
    [ep_0..ep_N-1]})``; a step takes one action per sub-env; ``episode_states[i].stopped`` makes a
    step leave sub-env ``i`` alone (how the vista-mani envs treat a stopped agent). Sub-envs with
    no action this round (an invalid action, an ended episode, no episode) are held that way for
    the step, so they do not move; their observation is not read. Observations and infos come to
    the host once per reset or step (:func:`to_host`), not once per slot."""

    waves = True

    def __init__(self, setup: WorkerSetup, n: int, env: Any = None) -> None:
        self.n, self.setup = n, setup
        self.wave: dict[int, tuple[dict, Any]] = {}
        """slot -> (its episode, (obs, info) of the wave's reset or the exception it raised)."""
        self.env = env if env is not None else make_env(setup, num_envs=n)

    def views(self, n: int) -> list[Any]:
        return [_SubEnv(self, i) for i in range(n)]

    def begin(self, starting: dict[int, Job]) -> None:
        """Reset every sub-env at once for the wave ``starting`` ({slot: job}); the slots'
        ``EpisodeRunner.begin`` then read their part (a failed reset fails each of them)."""
        fill = starting[min(starting)][1]
        eps = [starting[i][1] if i in starting else fill for i in range(self.n)]
        seeds = [episode_seed(self.setup.base_seed, str(e["id"])) for e in eps]
        try:
            obs, info = self.env.reset(seed=seeds, options={"episode": eps})
            result: Any = (to_host(obs), to_host(info))
        except Exception as e:  # each slot's EpisodeRunner.begin records it as its reset's
            result = e
        self.wave = {i: (starting[i][1], result) for i in starting}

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
            obs, info = to_host(obs), to_host(info)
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
        """The episode each busy slot runs (or starts next round)."""
        self._starting: list[int] = []
        """Slots given a job since the last round: they begin at the next round's start."""

    def close(self) -> None:
        for r in self.runners:
            r.close()
        self.envs.close()

    def free_slot(self) -> int | None:
        """A slot without an episode, or None when all are busy (with :attr:`SharedEnv.waves`:
        also while any episode of the running wave runs)."""
        if self.envs.waves and any(s not in self._starting for s in self.jobs):
            return None
        return next((i for i in range(len(self.runners)) if i not in self.jobs), None)

    def idle(self) -> bool:
        return not self.jobs

    def start(self, job: Job) -> None:
        """Give ``job`` = (episode index, episode) to a free slot; it begins with the next
        :meth:`round`, together with the other jobs started since (one batched reset for all)."""
        slot = self.free_slot()
        if slot is None:
            raise RuntimeError("BatchDriver.start: every slot is busy")
        self.jobs[slot] = job
        self._starting.append(slot)

    def _begin_started(self) -> list[EpisodeRecord]:
        """Begin the jobs given since the last round; the records of those whose start failed in
        the bookkeeping."""
        starting = {s: self.jobs[s] for s in self._starting}
        self._starting = []
        if not starting:
            return []
        try:
            self.envs.begin(starting)
        except self._catch as e:
            return [self._abandon(slot, e) for slot in starting]
        done = []
        for slot, (index, ep) in starting.items():
            try:
                self.runners[slot].begin(ep, index)
            except self._catch as e:
                done.append(self._abandon(slot, e))
        return done

    def _abandon(self, slot: int, e: BaseException) -> EpisodeRecord:
        index, ep = self.jobs.pop(slot)
        return self.runners[slot].abandon(ep, index, e)

    def round(self) -> list[EpisodeRecord]:
        """One step of every running slot; the records of the episodes that ended (any order)."""
        done = self._begin_started()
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
