"""``vista``: the imagine-and-align agent (Adaptive Imagination Scheduler, Visual Imagination Module,
Perceptual Alignment Filter, navigational chain-of-thought) on the CoW mapping/planning stack.

Per step (all from the agent's own sensors; nothing privileged):

1. **AIS** picks the imagination mode from the previous step's trajectory uncertainty
   ``u_t = 0.5 * H(reasoner distribution) + 0.5 * deviation`` (deviation: the share of the last 12
   poses that revisit an earlier spot, plus blocked moves) and the visual-semantic similarity ``s_t``
   (cosine of the filter encoder's embeddings of I_SD and O_t): **static** iff ``u_t < tau_u`` and
   ``s_t > tau_s``, else **dynamic**. ``ais=false`` is always dynamic.
2. **Imagination**. Static mode imagines from the instruction alone: the caption is the goal text
   + train-caption priors (fixed per episode), so I_SD is computed once, and I_inpaint is kept as
   it was. Dynamic mode is observation-driven: every ``inpaint_every`` steps and whenever the AIS
   switches to it, it re-captions the current view (goal + the furniture in view) and inpaints it
   (I_inpaint). I_SD is cached per caption. Why a refresh period:
   one diffusion call costs ~0.3 s on a CPU core (``imagine_steps`` DDIM steps), so redrawing on
   every step would cap the agent at ~1.5 decisions/s.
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

from vista_mani.agents.api import ACTION_NAMES, PolicyOptionError, TaskSpec
from vista_mani.agents.localizers.base import Localizer, make_localizer
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.nav.frontier import Frontier, FrontierContext
from vista_mani.agents.vista.reasoning.base import Candidate, ReasonerError, ReasoningInput


def make_reasoner(name: str, **options: Any):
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


def describe_attention(amap: np.ndarray, threshold: float) -> str:
    """'the mask highlights the left side of the view (12 % of pixels)'."""
    on = amap >= threshold
    frac = float(on.mean())
    if frac < 0.002:
        return "the mask highlights nothing in view"
    cols = np.flatnonzero(on.any(0))
    rows = np.flatnonzero(on.any(1))
    cx, cy = cols.mean() / amap.shape[1], rows.mean() / amap.shape[0]
    side = "left side" if cx < 0.38 else "right side" if cx > 0.62 else "centre"
    height = "upper" if cy < 0.38 else "lower" if cy > 0.62 else "middle"
    return f"the mask highlights the {height} {side} of the view ({100 * frac:.0f} % of pixels)"


class VistaPerception(Localizer):
    """The localizer slot of the CoW stack, filled by imagination + alignment (module docstring)."""

    name = "vista"
    privileged = False

    def __init__(self, policy: VistaPolicy):
        self.p = policy
        self.text = make_localizer("learned", {})
        self.threshold = float(self.text.threshold)

    def reset(self, goal: str, task: TaskSpec | None = None) -> None:
        super().reset(goal, task)
        self.text.reset(goal, task)

    def relevance(self, observation: dict) -> np.ndarray:
        return self.p._perceive(observation)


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
        threshold: float | None = 0.9,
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
        from vista_mani.agents.vista.ais import load_thresholds

        cal = load_thresholds()  # the train-episode calibration (`vista-mani train ais`)
        self.tau_u = float(tau_u if tau_u is not None else cal.get("tau_u", 0.5))
        self.tau_s = float(tau_s if tau_s is not None else cal.get("tau_s", 0.5))
        self.inpaint_every = int(inpaint_every)
        self.seed = int(seed)
        self.localizer = VistaPerception(self)
        opts: dict[str, Any] = {}
        if reasoner == "hf":
            if not reasoner_path:
                raise PolicyOptionError("reasoner=hf needs reasoner_path=DIR (a local causal LM)")
            opts = {"path": reasoner_path, **({"lora": reasoner_lora} if reasoner_lora else {})}
        elif reasoner == "openai":
            if not reasoner_url:
                raise PolicyOptionError("reasoner=openai needs reasoner_url=http://HOST:PORT/v1")
            opts = {"url": reasoner_url, "model": reasoner_model}
        try:
            self.reasoner = make_reasoner(reasoner, **opts)
        except ReasonerError as e:
            raise PolicyOptionError(str(e)) from e
        self.imaginer = self.paf = self.captioner = None
        if self.use_imagination or self.use_filter:
            from vista_mani.agents.vista.models import paf as P

            self.paf, self.paf_threshold = P.load_weights(paf_weights or P.DEFAULT_WEIGHTS)
        if self.use_imagination:
            from vista_mani.agents.vista.captions.template import TemplateCaptioner
            from vista_mani.agents.vista.imagination.base import make_imaginer

            iopts = {"path": imagination_path} if imagination_path else {}
            if imagination_backend == "diffusion":
                iopts = {"steps": int(imagine_steps)}
                if imagination_path:
                    iopts["weights"] = imagination_path
            self.imaginer = make_imaginer(imagination_backend, **iopts)
            self.captioner = TemplateCaptioner(localizer=self.localizer.text)
        self.commonsense_cue = None
        if commonsense:
            from vista_mani.agents.nav.commonsense import CommonsenseScorer

            self.commonsense_cue = CommonsenseScorer(landmarks=self.localizer.text)
        self.frontier_scorer = _ReasonerScorer(self)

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
        self._sd_cache: dict[str, np.ndarray] = {}
        self._inpaint: np.ndarray | None = None
        self._feat = None  # the filter's encoding of (I_SD, I_inpaint), reused until they change
        self._feat_key: tuple | None = None
        self._inpaint_count = 0
        self._u, self._s = 1.0, 0.0
        self._entropy = 1.0
        self._mode = "dynamic"
        self._caption = ""
        self._amap: np.ndarray | None = None
        self._attention_text = ""
        self._L: np.ndarray | None = None
        self._reasoning_input: ReasoningInput | None = None
        self._candidates_xy: list[tuple[float, float]] = []
        self._reasoning = None
        self._chosen_xy: tuple[float, float] | None = None
        self._poses: list[tuple[float, float]] = []
        self._trace: list[dict] = []
        self._lat: dict[str, float] = {}

    def episode_trace(self) -> list[dict]:
        return self._trace

    def video_overlay(self) -> tuple[list[tuple[str, np.ndarray]], list[str]]:
        """The last decision's images (I_SD, I_inpaint, A_t) and text for ``--video``."""
        blank = np.zeros((32, 32, 3), np.uint8)  # before the first step: same layout, empty panels
        sd = self._sd_cache.get(self._caption) if self._caption else None
        panels: list[tuple[str, np.ndarray]] = [
            ("I_SD", sd if sd is not None else blank),
            ("I_inpaint", self._inpaint if self._inpaint is not None else blank),
            ("A_t", self._amap if self._amap is not None else blank),
        ]
        r = self._trace[-1] if self._trace else {}
        lines = [
            f"mode {r.get('mode')} u={r.get('u')} s={r.get('s')} | {r.get('agent_mode')}",
            f"caption: {self._caption}" if self._caption else "caption: -",
            self._attention_text,
        ]
        if r.get("reasoning"):
            lines += [ln for ln in r["reasoning"].splitlines()]
        lines = (lines + [""] * 7)[:7]  # a fixed layout, so every video frame has one size
        return panels, lines

    def act(self, observation: dict) -> int:
        t0 = time.perf_counter()
        self._lat = {}
        self._reasoning = None
        self._reasoning_input = None
        action = super().act(observation)
        total = time.perf_counter() - t0
        r = self._reasoning
        self._trace.append(
            {
                "t": self.t - 1,
                "mode": self._mode,
                "u": round(self._u, 4),
                "s": round(self._s, 4),
                "caption": self._caption,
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
                "action": ACTION_NAMES[action] if 0 <= action < len(ACTION_NAMES) else action,
                "latency_ms": {
                    k: round(1000 * v, 2) for k, v in {**self._lat, "total": total}.items()
                },
            }
        )
        return action

    # --------------------------------------------------------------- perception
    def _timed(self, key: str, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self._lat[key] = self._lat.get(key, 0.0) + time.perf_counter() - t0
        return out

    def _deviation(self, pose) -> float:
        self._poses.append((pose.x, pose.y))
        recent = self._poses[-12:]
        older = np.asarray(self._poses[:-12]) if len(self._poses) > 12 else None
        revisit = 0.0
        if older is not None and len(older):
            d = np.hypot(*(np.asarray(recent)[:, None, :] - older[None]).transpose(2, 0, 1))
            revisit = float((d.min(1) < 0.3).mean())
        blocked = min(1.0, self._blocked_streak / 3)
        return min(1.0, revisit + blocked)

    def _perceive(self, obs: dict) -> np.ndarray:
        import torch

        from vista_mani.agents.vista.imagination.base import caption_seed
        from vista_mani.agents.vista.imagination.diffusion import inpaint_mask
        from vista_mani.agents.vista.models import paf as P

        pose = self.tracker.pose
        L = self._timed("localizer", self.localizer.text.relevance, obs)
        self._L = L
        rgb = np.asarray(obs["rgb"])
        if rgb.dtype != np.uint8:
            rgb = np.clip(rgb * (255 if rgb.max() <= 1.0 else 1), 0, 255).astype(np.uint8)
        rgb = rgb[..., :3]
        if self.commonsense_cue is not None:
            self._timed("commonsense", self.commonsense_cue.observe, obs, pose, self.map)
        # 1. AIS (from the previous step's u and s)
        self._prev_mode = self._mode
        self._u = 0.5 * self._entropy + 0.5 * self._deviation(pose)
        if not self.use_imagination:
            self._mode = "none"
        elif self.use_ais and self._u < self.tau_u and self._s > self.tau_s:
            self._mode = "static"
        else:
            self._mode = "dynamic"
        self._attention_text = ""
        if self.paf is None:
            self._amap = L
            self._attention_text = describe_attention(L, self.threshold)
            return L
        S = self.paf.cfg.image_size
        o = P.to_input(rgb[None], S)
        # 2. imagination
        if self.use_imagination:
            goal = self.goal
            # static mode is instruction-driven: it keeps the last I_inpaint and only imagines
            # from the goal text; dynamic mode redraws the view (and re-captions it) on refreshes
            refresh = self._inpaint is None or (
                self._mode == "dynamic"
                and (self.t % self.inpaint_every == 0 or self._prev_mode != "dynamic")
            )
            if self._mode == "static":
                cap = self.captioner.static(goal, self.category)
            elif refresh or not self._caption:
                cap = self._timed("caption", self.captioner.dynamic, goal, rgb, self.category)
            else:
                cap = self._caption  # dynamic between refreshes: keep the last view's caption
            self._caption = cap
            if cap not in self._sd_cache:
                self._sd_cache[cap] = self._timed(
                    "imagine", self.imaginer.imagine, cap, caption_seed(cap) ^ self.seed
                )
            sd_img = self._sd_cache[cap]
            if refresh:
                small = (o[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                self._inpaint = self._timed(
                    "inpaint", self.imaginer.inpaint, small, inpaint_mask((S, S)), cap,
                    caption_seed(cap) + 1,
                )  # fmt: skip
                self._inpaint_count += 1
            key = (cap, self._inpaint_count)
            if key != self._feat_key:  # re-encode the imagined inputs only when they change
                self._feat = self._timed(
                    "filter_encode", self._encode_imagined,
                    P.to_input(sd_img[None], S), P.to_input(self._inpaint[None], S),
                )  # fmt: skip
                self._feat_key = key
        elif self._feat is None:
            self._feat = self._encode_imagined(torch.zeros_like(o), torch.zeros_like(o))
        # 3. alignment
        t0 = time.perf_counter()
        with torch.no_grad():
            logits, e_obs, e_sd = self.paf(o, return_embeddings=True, imagined_features=self._feat)
            if self.use_imagination:
                self._s = float((e_obs[0] * e_sd[0]).sum())
            a = torch.nn.functional.interpolate(
                torch.sigmoid(logits), size=L.shape, mode="bilinear", align_corners=False
            )
        amap = a[0, 0].numpy()
        self._lat["filter"] = time.perf_counter() - t0
        self._amap = amap
        self._attention_text = describe_attention(amap, self.paf_threshold)
        if not self.use_filter:
            return L
        from scipy import ndimage

        support = ndimage.binary_dilation(amap >= self.paf_threshold, iterations=8)
        return np.where(support, L, 0.5 * L).astype(np.float32)

    def _encode_imagined(self, sd, inp):
        import torch

        with torch.no_grad():
            return self.paf.encode_imagined(sd, inp)

    # ------------------------------------------------------------------ reasoning
    def _reason(self, frontiers: Sequence[Frontier], ctx: FrontierContext) -> list[float]:
        t0 = time.perf_counter()
        cands = []
        keys = "ABCD"
        amap = self._amap if self._amap is not None else np.zeros((1, 1), np.float32)
        for k, f in zip(keys, frontiers[:4], strict=False):
            att = direction_peak(amap, f.bearing_deg)
            ev = direction_peak(self._L, f.bearing_deg) if self._L is not None else 0.0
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
            mode=self._mode,
            caption=self._caption,
        )
        out = self.reasoner.reason(inp, cot=self.use_cot)
        self._reasoning = out
        self._reasoning_input = inp
        self._candidates_xy = [tuple(map(float, f.goal_xy)) for f in frontiers[: len(cands)]]
        self._entropy = out.entropy()
        i = keys.index(out.choice) if out.choice in keys[: len(cands)] else 0
        self._chosen_xy = frontiers[i].goal_xy
        self._lat["reason"] = self._lat.get("reason", 0.0) + time.perf_counter() - t0
        scores = [-1.0 - r for r in range(len(frontiers))]
        for j, c in enumerate(cands):
            scores[j] = out.probs.get(c.key, 0.0)
        scores[i] = 2.0
        return scores


class _ReasonerScorer:
    """Adapts the reasoner to the frontier explorer's scorer protocol."""

    def __init__(self, policy: VistaPolicy):
        self.policy = policy

    def __call__(self, frontiers: Sequence[Frontier], context: FrontierContext) -> list[float]:
        return self.policy._reason(frontiers, context)
