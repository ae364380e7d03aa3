"""Batch evaluation of a policy on an episode split: ``evaluate(EvalConfig(...)) -> EvalResult``.

How a run goes:

1. Everything that can be checked up front is checked before anything is written (:mod:`.config`):
   the preset (``vista_mani.envs.presets.get_preset``), the policy spec and its options (registry),
   the split (``vista_mani.envs.episodes.io.load_split``), ``--episodes N`` (the first N episodes in
   the split's fixed order), that every episode's task has a scorer, and, for ``--resume``, that
   ``DIR/episodes.jsonl`` was written by the same configuration. Bad input raises
   :class:`EvalConfigError` naming the field and the value.
2. The run directory is locked (:mod:`.rundir`: ``DIR/.lock``; a second run or a ``--resume``
   beside a live one is refused) and ``DIR/run.json`` records the run's identity (data-set hash,
   package version and commit, policy and options, weight hashes, seed, shard) before the first
   episode; ``--resume`` refuses when any of it differs (``--force`` overrides, recorded there).
   Episodes run on a backend: ``local`` (:mod:`.pool`, ``multiprocessing`` *spawn* workers) or
   ``ray`` (:mod:`.ray_pool`, one actor per worker, a local instance or ``--ray-address``). Each
   worker starts with ``LP_NUM_THREADS=1 OMP_NUM_THREADS=1`` (and ``torch.set_num_threads(1)``) set
   before sapien or torch is imported, makes the environment once (``gym.make(env_id, preset=,
   split=, privileged=, width=, height=)`` wrapped in ManiSkill's ``CPUGymWrapper``) and the policy
   once, and then runs one episode per request with ``env.reset(seed=episode_seed, options={"episode":
   ep})`` (:mod:`.loop`); a worker keeps to one scene while it has episodes left (:mod:`.schedule`:
   a scene change rebuilds the scene). ``workers=0`` runs everything in the calling process
   (debugging, tests; no isolation). ``--shard I/N`` runs every N-th episode; ``vista-mani merge``
   joins shards (:mod:`vista_mani.eval.merge`). ``--episodes-file`` runs a user's own episodes,
   validated first (:mod:`.episode_file`). ``--batch-size N`` runs N episode slots per worker in
   lockstep (:mod:`.batch`: a policy with ``act_batch`` gets their observations in one call); the
   records are those of ``--batch-size 1``.
3. The per-episode seed is :func:`episode_seed` (a hash of the base seed and the episode id): it
   seeds the environment's reset and the policy (``TaskSpec.seed``), so a record depends neither on
   the worker count nor on the order in which episodes ran.
4. The main process shows a progress bar and appends each record (:class:`EpisodeRecord`,
   :mod:`.records`) to ``DIR/episodes.jsonl`` the moment it arrives (flush + fsync); at the end it
   writes ``summary.json`` / ``summary.md`` from the file, sorted by the split's order
   (:mod:`vista_mani.eval.results`), plus the tasks' own metrics (:mod:`.evaluate`).

An exception in the policy (or in the simulator), ``SystemExit`` included, ends the episode with
termination ``"error"`` and a traceback summary in ``error``; the run goes on. An episode past
``--episode-timeout`` seconds (default 600) has its worker killed: the record is an ``"error"``
naming the timeout, with the steps taken so far. A worker process that dies (``os._exit``, a
segfault) is reported the same way with its exit code, and a fresh worker takes over; a worker above
``--max-worker-rss`` MiB is replaced between episodes. SIGTERM stops the workers and leaves a
resumable run (exit 143); ``--resume --retry-errors`` runs error records again. A worker that cannot
even start (environment or policy construction fails) aborts the run with
:class:`WorkerStartError` and its traceback.

The trajectory is ``info["agent_pose"]`` ([x, y, z, yaw_deg, horizon_deg]) after reset and after every
step (:mod:`.trajectory`); the runner reads it for bookkeeping, the policy never sees ``info``.

Tasks: the split is loaded for the environment's task (:func:`env_task`: the class attribute ``TASK``
of a registered ManiSkill env, else ``"objectnav"``). Each episode is scored by the scorer of its
``task`` (:mod:`.tasks`: ``objectnav`` and ``langobjectnav`` by the RoboTHOR rules, ``r2r`` by the R2R
rules with nDTW / SDTW, which its records and summaries add). When an episode has an ``instruction``
(or ``description``), the policy gets it in ``TaskSpec.instruction`` and as
``observation["instruction"]`` at every step.

Each record names the observation keys the policy was granted (``privileged_keys``, ``sensors``:
:mod:`vista_mani.agents.api`); records of schema 1.0, without them, still load (:mod:`.records`).
"""

from vista_mani.eval.run.config import (
    EvalConfig,
    EvalConfigError,
    RunPlan,
    WorkerSetup,
    WorkerStartError,
    env_task,
    episode_seed,
    prepare,
)
from vista_mani.eval.run.evaluate import EvalResult, evaluate
from vista_mani.eval.run.records import SCHEMA_VERSION, EpisodeRecord, Score
from vista_mani.eval.run.tasks import SCORERS, TaskScorer, UnknownTaskError, scorer_for

__all__ = [
    "SCHEMA_VERSION",
    "SCORERS",
    "EpisodeRecord",
    "EvalConfig",
    "EvalConfigError",
    "EvalResult",
    "RunPlan",
    "Score",
    "TaskScorer",
    "UnknownTaskError",
    "WorkerSetup",
    "WorkerStartError",
    "env_task",
    "episode_seed",
    "evaluate",
    "prepare",
    "scorer_for",
]
