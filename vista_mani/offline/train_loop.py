"""The bookkeeping the project's trainers share: schedule, budgets, early stopping, checkpoints.

Why one helper: the learned localizer, the diffusion imaginer and the alignment filter must all be
reproducible the same way: a fixed seed, a warm-up + cosine schedule over ``steps``, an evaluation
every ``eval_every`` steps that keeps the best held-out state, a checkpoint at every evaluation that
``--resume`` continues bit-exactly (model, optimiser, numpy and torch RNG states), a wall-clock limit
(``time_limit_min``, 0 = none) and ``stop_at`` to replay a run that the limit cut, with the same
learning rates. The loop writes only ``<work>/checkpoint.pt``; each trainer writes its own weights
and card. A trainer's config needs the fields ``steps``, ``eval_every``, ``patience``,
``time_limit_min``, ``stop_at`` (and ``lr``, ``warmup`` for :meth:`TrainLoop.lr_at`).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np


def start_run(cfg: Any) -> tuple[np.random.Generator, Path]:
    """Threads, torch seed, the numpy RNG and the work folder, in this order (the order is part of
    what makes a run reproducible)."""
    import torch

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    work = Path(cfg.work)
    work.mkdir(parents=True, exist_ok=True)
    return rng, work


class TrainLoop:
    """One trainer's loop state. Construct it with the model and optimiser, then :meth:`start` it
    (resume, progress bar, clock) right before the first step."""

    def __init__(
        self,
        cfg: Any,
        work: Path,
        model,
        opt,
        rng: np.random.Generator,
        higher_is_better: bool,
    ):
        self.cfg, self.model, self.opt, self.rng = cfg, model, opt, rng
        self.higher = higher_is_better
        self.ckpt = Path(work) / "checkpoint.pt"
        self.state: dict = {
            "step": 0,
            "elapsed": 0.0,
            "best": -1.0 if higher_is_better else math.inf,
            "best_step": 0,
            "bad": 0,
            "history": [],
        }
        self.best_state: dict | None = None
        self.bar = None
        self.losses: list[float] = []
        self.stop = ""
        self._over = self._cut = False
        self.t_start = time.time()

    def start(self, desc: str, resume: bool = False, progress: bool = True) -> None:
        """Continue from ``<work>/checkpoint.pt`` when ``resume`` (model, optimiser, state, numpy
        and torch RNG), open the ``desc`` progress bar, start the wall clock."""
        import torch

        cfg, model, opt, rng = self.cfg, self.model, self.opt, self.rng
        if resume and self.ckpt.is_file():
            c = torch.load(self.ckpt, map_location="cpu", weights_only=False)
            model.load_state_dict(c["model"])
            opt.load_state_dict(c["opt"])
            self.state, self.best_state = c["state"], c["best_state"]
            rng.bit_generator.state = c["rng"]
            torch.set_rng_state(c["torch_rng"])
            print(f"resumed at step {self.state['step']}", file=sys.stderr)
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(
                total=cfg.steps,
                initial=self.state["step"],
                desc=desc,
                file=sys.stderr,
                dynamic_ncols=True,
            )
        self.t_start = time.time() - self.state["elapsed"]

    # ------------------------------------------------------------------ schedule
    def lr_at(self, step: int) -> float:
        cfg = self.cfg
        if step < cfg.warmup:
            return cfg.lr * (step + 1) / cfg.warmup
        t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
        return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))

    def set_lr(self) -> None:
        for g in self.opt.param_groups:
            g["lr"] = self.lr_at(self.state["step"])

    @property
    def step(self) -> int:
        return self.state["step"]

    @property
    def running(self) -> bool:
        return self.state["step"] < self.cfg.steps and not self.stop

    def minutes(self) -> float:
        return (time.time() - self.t_start) / 60

    # ------------------------------------------------------------------ per step
    def step_done(self, step_loss: float, **postfix: str) -> bool:
        """Count a finished optimiser step; True when an evaluation is due now."""
        cfg = self.cfg
        self.state["step"] += 1
        self.losses.append(float(step_loss))
        if self.bar is not None:
            self.bar.update(1)
            if postfix:
                self.bar.set_postfix(**postfix)
        last = self.state["step"] >= cfg.steps
        self._over = cfg.time_limit_min > 0 and self.minutes() > cfg.time_limit_min
        self._cut = cfg.stop_at > 0 and self.state["step"] >= cfg.stop_at
        return self.state["step"] % cfg.eval_every == 0 or last or self._over or self._cut

    def record(self, metric: float, **entry: Any) -> str:
        """After an evaluation: history, best state, checkpoint; returns the stop reason ('' = go on)."""
        import torch

        cfg, st = self.cfg, self.state
        st["history"].append(
            {
                "step": st["step"],
                "loss": float(np.mean(self.losses[-cfg.eval_every :])),
                **entry,
                "minutes": round(self.minutes(), 2),
            }
        )
        better = metric > st["best"] if self.higher else metric < st["best"]
        if better:
            st.update(best=metric, best_step=st["step"], bad=0)
            self.best_state = {k: v.clone() for k, v in self.model.state_dict().items()}
        else:
            st["bad"] += 1
        st["elapsed"] = time.time() - self.t_start
        torch.save(
            {
                "model": self.model.state_dict(),
                "opt": self.opt.state_dict(),
                "state": st,
                "best_state": self.best_state,
                "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "config": asdict(cfg),
            },
            self.ckpt,
        )
        if st["bad"] >= cfg.patience:
            self.stop = f"early stop: no held-out improvement in {cfg.patience} evaluations"
        elif self._cut:
            self.stop = f"stop_at {cfg.stop_at} steps"
        elif self._over:
            self.stop = f"time limit {cfg.time_limit_min} min"
        return self.stop

    def finish(self) -> dict:
        """Close the bar, load the best state into the model; returns the card's training fields."""
        if self.bar is not None:
            self.bar.close()
        self.model.load_state_dict(self.best_state)
        return {
            "steps": self.state["step"],
            "best_step": self.state["best_step"],
            "stop": self.stop or "step budget",
            "train_minutes": round(self.minutes(), 2),
            "history": self.state["history"],
        }
