"""``vista``: the imagine-and-align agent (Adaptive Imagination Scheduler, Visual Imagination Module,
Perceptual Alignment Filter, navigational chain-of-thought) on the CoW mapping/planning stack.

Per step (all from the agent's own sensors; nothing privileged):

1. **AIS** (:mod:`vista_mani.agents.vista.ais`) picks the imagination mode from the previous step's
   trajectory uncertainty ``u_t = 0.5 * H(reasoner distribution) + 0.5 * deviation`` (deviation:
   the share of the last 12 poses that revisit an earlier spot, plus blocked moves) and the
   visual-semantic similarity ``s_t`` (cosine of the filter encoder's embeddings of I_SD and O_t):
   **static** iff ``u_t < tau_u`` and ``s_t > tau_s``, else **dynamic**. ``ais=false`` is always
   dynamic.
2. **Imagination** (:mod:`vista_mani.agents.vista.perception`, like step 3). Static mode imagines
   from the instruction alone: the caption is the goal text + train-caption priors (fixed per
   episode), so I_SD is computed once, and I_inpaint is kept as it was. Dynamic mode is
   observation-driven: every ``inpaint_every`` steps and whenever the AIS switches to it, it
   re-captions the current view (goal + the furniture in view) and inpaints it (I_inpaint). I_SD is
   cached per caption. Why a refresh period: one diffusion call costs ~0.3 s on a CPU core
   (``imagine_steps`` DDIM steps), so redrawing on every step would cap the agent at ~1.5
   decisions/s.
3. **Alignment**: the filter gives A_t over the view. The goal evidence the planner acts on is the
   learned text localizer's map L_t *verified* by A_t: pixels outside the (dilated) filter mask are
   halved, so only pixels both support reach the localizer's threshold (``filter=false``: L_t alone).
4. **Reasoning**: while exploring, the reasoner chooses among the four nearest frontiers (the
   candidates A-D) from textual/numeric cues (the peak of A_t and of the text localizer's map in
   each direction, commonsense evidence, distance, continuity); its distribution orders the
   frontiers, and its entropy feeds u_t.
5. The CoW stack turns the choice into discrete actions: exploit and Stop as in ``cow``.

Ablations: ``imagination=false`` (filter with the imagined inputs blanked), ``filter=false``,
``ais=false``, ``cot=false`` (same cues, no reasoning stages). :meth:`VistaPolicy.episode_trace`
returns the per-step record (mode, u_t, s_t, caption, attention summary, the CoT text, action,
per-stage latency) that the runner writes to ``traces/<episode>.jsonl``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from vista_mani.agents.api import PolicyOptionError, TaskSpec
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.nav.frontier import Frontier, FrontierContext
from vista_mani.agents.vista.ais import ImaginationScheduler, resolve_thresholds
from vista_mani.agents.vista.captions.template import TemplateCaptioner
from vista_mani.agents.vista.imagination.base import Imaginer, make_imaginer
from vista_mani.agents.vista.perception import (
    ImagineAndAlign,
    StageTimer,
    VistaPerception,
    as_rgb8,
    describe_attention,
    verified_evidence,
)
from vista_mani.agents.vista.reasoning.base import (
    Candidate,
    Reasoner,
    ReasonerError,
    ReasoningInput,
)
from vista_mani.envs.actions import ACTIONS


def make_reasoner(name: str, **options: Any) -> Reasoner:
    if name == "rules":
        from vista_mani.agents.vista.reasoning.rules import RulesReasoner

        return RulesReasoner(**options)
    if name == "hf":
        from vista_mani.agents.vista.reasoning.hf import HFReasoner

        return HFReasoner(**options)
    if name == "openai":
        from vista_mani.agents.vista.reasoning.openai_client import OpenAIReasoner

        return OpenAIReasoner(**options)
    raise ReasonerError(f"unknown reasoner {name!r}; known: rules, hf, openai")


def _build_reasoner(
    name: str, path: str | None, lora: str | None, url: str | None, model: str
) -> Reasoner:
    """The reasoner the policy options ask for; a missing or bad option is a PolicyOptionError."""
    opts: dict[str, Any] = {}
    if name == "hf":
        if not path:
            raise PolicyOptionError("reasoner=hf needs reasoner_path=DIR (a local causal LM)")
        opts = {"path": path, **({"lora": lora} if lora else {})}
    elif name == "openai":
        if not url:
            raise PolicyOptionError("reasoner=openai needs reasoner_url=http://HOST:PORT/v1")
        opts = {"url": url, "model": model}
    try:
        return make_reasoner(name, **opts)
    except ReasonerError as e:
        raise PolicyOptionError(str(e)) from e


def _build_imaginer(backend: str, path: str | None, steps: int) -> Imaginer:
    """The imagination backend; ``path`` is the diffusion weights, or another backend's model."""
    options: dict[str, Any] = {"path": path} if path else {}
    if backend == "diffusion":
        options = {"steps": int(steps)}
        if path:
            options["weights"] = path
    return make_imaginer(backend, **options)


def direction_peak(amap: np.ndarray, bearing_deg: float, hfov_deg: float = 90.0) -> float:
    """The strongest response of ``amap`` in the image column band a bearing falls in (0 when
    out of view). Why the peak, not the mean: goal maps are sparse (a mug covers < 1 % of the
    view), so a band mean stays near 0 and could never outweigh a metre of path in the reasoner;
    the peak reads as "how sure is the map that the goal lies this way", in [0, 1]."""
    half = hfov_deg / 2
    if abs(bearing_deg) > half:
        return 0.0
    w = amap.shape[1]
    # bearing is CCW-positive (left); image x grows to the right
    x = (0.5 - math.tan(math.radians(bearing_deg)) / (2 * math.tan(math.radians(half)))) * w
    lo, hi = int(max(0, x - w / 8)), int(min(w, x + w / 8))
    return float(amap[:, lo:hi].max()) if hi > lo else 0.0


class VistaPolicy(CowPolicy):
    """The VISTA agent (see the module docstring).

    Options: ``imagination``, ``filter``, ``ais``, ``cot`` (ablations, default true);
    ``reasoner`` (``rules`` / ``hf`` / ``openai``) with ``reasoner_path``, ``reasoner_lora``,
    ``reasoner_url``, ``reasoner_model``; ``imagination_backend`` (``diffusion`` / ``retrieval`` /
    ``sd15``) with ``imagination_path`` and ``imagine_steps`` (DDIM steps of the diffusion backend,
    default 8; the models page measures 20); ``tau_u``, ``tau_s`` (AIS thresholds, calibrated on train
    episodes), ``inpaint_every``, ``paf_weights``, ``threshold`` (the evidence threshold, default: the
    learned localizer's), ``commonsense`` (ESC-style evidence as a reasoner cue), ``seed``.
    """

    def __init__(
        self,
        imagination: bool = True,
        filter: bool = True,  # noqa: A002 - the option's public name
        ais: bool = True,
        cot: bool = True,
        reasoner: str = "rules",
        reasoner_path: str | None = None,
        reasoner_lora: str | None = None,
        reasoner_url: str | None = None,
        reasoner_model: str = "default",
        imagination_backend: str = "diffusion",
        imagination_path: str | None = None,
        tau_u: float | None = None,
        tau_s: float | None = None,
        inpaint_every: int = 8,
        imagine_steps: int = 8,
        paf_weights: str | None = None,
        threshold: float | None = None,
        commonsense: bool = True,
        seed: int = 0,
        spin_steps: int = 12,
        stop_distance: float = 0.95,
        approach_distance: float = 0.8,
    ) -> None:
        super().__init__(
            localizer="learned",
            threshold=threshold,
            commonsense=False,
            spin_steps=spin_steps,
            stop_distance=stop_distance,
            approach_distance=approach_distance,
        )
        if inpaint_every < 1:
            raise PolicyOptionError(f"option inpaint_every={inpaint_every}: must be >= 1")
        if imagine_steps < 1:
            raise PolicyOptionError(f"option imagine_steps={imagine_steps}: must be >= 1")
        self.use_imagination, self.use_filter = bool(imagination), bool(filter)
        self.use_ais, self.use_cot = bool(ais), bool(cot)
        # thresholds: the options, else the train-episode calibration (`vista-mani train ais`)
        self.ais = ImaginationScheduler(
            *resolve_thresholds(tau_u, tau_s),
            imagination=self.use_imagination,
            adaptive=self.use_ais,
        )
        self.inpaint_every = int(inpaint_every)
        self.seed = int(seed)
        self.timer = StageTimer()
        self.localizer = VistaPerception(self._perceive)
        self.reasoner = _build_reasoner(
            reasoner, reasoner_path, reasoner_lora, reasoner_url, reasoner_model
        )
        self.alignment: ImagineAndAlign | None = None
        if self.use_imagination or self.use_filter:
            from vista_mani.agents.vista.models.paf import DEFAULT_WEIGHTS, load_weights

            paf, paf_threshold = load_weights(paf_weights or DEFAULT_WEIGHTS)
            imaginer = captioner = None
            if self.use_imagination:
                imaginer = _build_imaginer(imagination_backend, imagination_path, imagine_steps)
                captioner = TemplateCaptioner(localizer=self.localizer.text)
            self.alignment = ImagineAndAlign(
                paf, paf_threshold, self.timer, imaginer, captioner, self.seed
            )
        self.commonsense_cue = None
        if commonsense:
            from vista_mani.agents.nav.commonsense import CommonsenseScorer

            self.commonsense_cue = CommonsenseScorer(landmarks=self.localizer.text)
        self.frontier_scorer = self._reason  # the explorer's FrontierScorer

    @classmethod
    def privileged_for(cls, options: dict) -> bool:
        """Never: VISTA reads only RGB, depth, intrinsics, camera pose and the instruction."""
        return False

    # ------------------------------------------------------------------ episode
    def reset(self, task: TaskSpec) -> None:
        super().reset(task)
        self.category = task.target_category if task.task != "r2r" else None
        # the reasoner sees the whole instruction; perception searches for self.goal (for R2R the
        # grounded goal landmark, :func:`vista_mani.agents.localizers.base.goal_text`)
        self.instruction = task.instruction or self.goal
        if self.commonsense_cue is not None:
            self.commonsense_cue.reset(self.goal, task)
        self.ais.reset()
        if self.alignment is not None:
            self.alignment.reset()
        self._attention: np.ndarray | None = None  # A_t (L_t itself without a filter)
        self._attention_text = ""
        self._evidence: np.ndarray | None = None  # L_t, the text localizer's map
        self._reasoning_input: ReasoningInput | None = None
        self._candidates_xy: list[tuple[float, float]] = []
        self._reasoning = None
        self._chosen_xy: tuple[float, float] | None = None
        self._trace: list[dict] = []

    @property
    def caption(self) -> str:
        return self.alignment.caption if self.alignment is not None else ""

    def episode_trace(self) -> list[dict]:
        return self._trace

    def video_overlay(self) -> tuple[list[tuple[str, np.ndarray]], list[str]]:
        """The last decision's images (I_SD, I_inpaint, A_t) and text for ``--video``."""
        blank = np.zeros((32, 32, 3), np.uint8)  # before the first step: same layout, empty panels
        imagined = self.alignment.imagined if self.alignment is not None else None
        inpainted = self.alignment.inpainted if self.alignment is not None else None
        panels: list[tuple[str, np.ndarray]] = [
            ("I_SD", imagined if imagined is not None else blank),
            ("I_inpaint", inpainted if inpainted is not None else blank),
            ("A_t", self._attention if self._attention is not None else blank),
        ]
        r = self._trace[-1] if self._trace else {}
        lines = [
            f"mode {r.get('mode')} u={r.get('u')} s={r.get('s')} | {r.get('agent_mode')}",
            f"caption: {self.caption}" if self.caption else "caption: -",
            self._attention_text,
        ]
        if r.get("reasoning"):
            lines += [ln for ln in r["reasoning"].splitlines()]
        lines = (lines + [""] * 7)[:7]  # a fixed layout, so every video frame has one size
        return panels, lines

    def act(self, observation: dict) -> int:
        t0 = time.perf_counter()
        self.timer.clear()
        self._reasoning = None
        self._reasoning_input = None
        action = super().act(observation)
        total = time.perf_counter() - t0
        r = self._reasoning
        self._trace.append(
            {
                "t": self.t - 1,
                "mode": self.ais.mode,
                "u": round(self.ais.uncertainty, 4),
                "s": round(self.ais.similarity, 4),
                "caption": self.caption,
                "attention": self._attention_text,
                "agent_mode": self.mode,
                "reasoning": r.text if r else None,
                "choice": r.choice if r else None,
                "probs": {k: round(v, 4) for k, v in r.probs.items()} if r else None,
                # the reasoner's full input and the candidates' positions in the agent's own map
                # frame (start pose = origin, facing +x): what `vista-mani train reasoner` labels
                # with expert choices (it converts them with the episode's start pose)
                "reasoning_input": asdict(self._reasoning_input) if r else None,
                "candidates_xy": self._candidates_xy if r else None,
                "action": ACTIONS[action] if 0 <= action < len(ACTIONS) else action,
                "latency_ms": {
                    k: round(1000 * v, 2) for k, v in {**self.timer.seconds, "total": total}.items()
                },
            }
        )
        return action

    # --------------------------------------------------------------- perception
    def _perceive(self, obs: dict) -> np.ndarray:
        """Steps 1-3 of the module docstring: the goal evidence of this observation."""
        pose = self.tracker.pose
        evidence = self.timer.run("localizer", self.localizer.text.relevance, obs)
        self._evidence = evidence
        rgb = as_rgb8(obs["rgb"])
        if self.commonsense_cue is not None:
            self.timer.run("commonsense", self.commonsense_cue.observe, obs, pose, self.map)
        mode = self.ais.update((pose.x, pose.y), self._blocked_streak)
        if self.alignment is None:  # no filter: the text localizer alone
            self._attention = evidence
            self._attention_text = describe_attention(evidence, self.threshold)
            return evidence
        refresh = self.alignment.imagines and self.ais.refresh_due(
            self.t, self.inpaint_every, self.alignment.inpainted is not None
        )
        attention, similarity = self.alignment.attend(
            rgb, evidence.shape, self.goal, self.category, mode, refresh
        )
        if similarity is not None:
            self.ais.similarity = similarity
        self._attention = attention
        self._attention_text = describe_attention(attention, self.alignment.threshold)
        if not self.use_filter:
            return evidence
        return verified_evidence(evidence, attention, self.alignment.threshold)

    # ------------------------------------------------------------------ reasoning
    def _reason(self, frontiers: Sequence[Frontier], ctx: FrontierContext) -> list[float]:
        t0 = time.perf_counter()
        cands = []
        keys = "ABCD"
        amap = self._attention if self._attention is not None else np.zeros((1, 1), np.float32)
        for k, f in zip(keys, frontiers[:4], strict=False):
            att = direction_peak(amap, f.bearing_deg)
            ev = (
                direction_peak(self._evidence, f.bearing_deg) if self._evidence is not None else 0.0
            )
            cs = self.commonsense_cue.semantic_score(f.centroid_xy) if self.commonsense_cue else 0.0
            prev = 0.0
            if self._chosen_xy is not None:
                prev = float(np.min(np.hypot(*(f.cells_xy - np.asarray(self._chosen_xy)).T)) < 0.5)
            side = "ahead" if abs(f.bearing_deg) < 30 else "left" if f.bearing_deg > 0 else "right"
            desc = (
                f"frontier {f.distance:.1f} m away, {side} ({f.bearing_deg:+.0f} deg), "
                f"attention {att:.2f}, text evidence {ev:.2f}, commonsense {cs:+.1f}"
                + (", current route" if prev else "")
            )
            cands.append(
                Candidate(
                    k,
                    desc,
                    (
                        ("attention", att),
                        ("evidence", ev),
                        ("commonsense", cs),
                        ("distance_m", f.distance),
                        ("previous", prev),
                    ),
                )
            )
        inp = ReasoningInput(
            instruction=self.instruction,
            candidates=tuple(cands),
            attention=self._attention_text,
            map=f"{len(frontiers)} frontiers; step {self.t}",
            history=tuple(str(x["action"]) for x in self._trace[-5:]),
            mode=self.ais.mode,
            caption=self.caption,
        )
        out = self.reasoner.reason(inp, cot=self.use_cot)
        self._reasoning = out
        self._reasoning_input = inp
        self._candidates_xy = [tuple(map(float, f.goal_xy)) for f in frontiers[: len(cands)]]
        self.ais.entropy = out.entropy()
        i = keys.index(out.choice) if out.choice in keys[: len(cands)] else 0
        self._chosen_xy = frontiers[i].goal_xy
        self.timer.add("reason", time.perf_counter() - t0)
        scores = [-1.0 - r for r in range(len(frontiers))]
        for j, c in enumerate(cands):
            scores[j] = out.probs.get(c.key, 0.0)
        scores[i] = 2.0
        return scores
