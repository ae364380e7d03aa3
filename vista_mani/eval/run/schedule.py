"""Per-scene job scheduling: a worker runs consecutive episodes of one scene.

The split's fixed order interleaves scenes, so a worker that took jobs in that order rebuilt (ManiSkill
*reconfigure*) its scene, and recomputed the scene's geometry, before nearly every episode. A free
worker here takes the next job of the scene it holds; when that scene has none left, the scene with
the most remaining jobs that no other worker holds (else the one with the most remaining jobs, held
or not, so that no worker idles while jobs wait). Within a scene the jobs keep their order.

Only the order in which episodes run changes: a record depends on the episode and its seed alone, and
the caller sorts records into the split's order for the summary.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Hashable, Iterable
from typing import Any

Job = tuple[int, dict]
"""(episode index in the selection, episode)."""


def job_scene(job: Job) -> Hashable:
    """The scene a job plays (``None`` for an episode without one: all such jobs form one group)."""
    scene = job[1].get("scene")
    return scene if isinstance(scene, Hashable) else repr(scene)


class SceneScheduler:
    """Hands jobs to workers scene by scene; ``take(worker)`` until it returns ``None``."""

    def __init__(self, jobs: Iterable[Job]) -> None:
        self._queues: dict[Hashable, deque[Job]] = {}
        for job in jobs:
            self._queues.setdefault(job_scene(job), deque()).append(job)
        self._held: dict[Any, Hashable] = {}
        self._left = sum(len(q) for q in self._queues.values())

    def __len__(self) -> int:
        """Jobs not handed out yet."""
        return self._left

    def take(self, worker: Any) -> Job | None:
        """The next job for ``worker`` (any hashable id), or ``None`` when every job is handed out."""
        scene = self._held.get(worker)
        if worker not in self._held or not self._queues.get(scene):
            scene = self._pick(worker)
            if scene is None:
                self._held.pop(worker, None)
                return None
            self._held[worker] = scene
        self._left -= 1
        return self._queues[scene].popleft()

    def release(self, worker: Any) -> None:
        """``worker`` is gone (stopped, died, killed): its scene is free for the others."""
        self._held.pop(worker, None)

    def put_back(self, job: Job) -> None:
        """Return a job handed out but never started; it runs before its scene's other jobs."""
        self._queues.setdefault(job_scene(job), deque()).appendleft(job)
        self._left += 1

    def _pick(self, worker: Any) -> Hashable | None:
        held_by_others = {s for w, s in self._held.items() if w != worker}
        best: Hashable | None = None
        best_key: tuple[int, int] | None = None
        for scene, q in self._queues.items():  # insertion order: ties go to the earlier scene
            if not q:
                continue
            key = (int(scene not in held_by_others), len(q))
            if best_key is None or key > best_key:
                best, best_key = scene, key
        return best
