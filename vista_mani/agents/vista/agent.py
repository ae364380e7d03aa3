"""``vista``: the imagine-and-align agent (Adaptive Imagination Scheduler, Visual Imagination Module,
Perceptual Alignment Filter, navigational chain-of-thought) on the CoW mapping/planning stack.

Per step (all from the agent's own sensors; nothing privileged):

1. **AIS** (:mod:`vista_mani.agents.vista.ais`) picks the imagination mode from the trajectory
   uncertainty u_t (the reasoner's entropy and the path deviation) and the similarity s_t of the
   current view to the imagination of the *final* goal (every step, whatever the mode).
2. **Imagination** (:mod:`vista_mani.agents.vista.perception`). Static mode: the final goal,
   imagined once from the instruction. Dynamic mode: the *immediate* goal -- the furniture the goal
   is most likely near by the commonsense priors, skipping furniture already searched
   (:meth:`TemplateCaptioner.immediate`) -- imagined, and the current view inpainted with it every
   ``inpaint_every`` steps (at most that often when the modes alternate).
3. **Alignment**: the goal-conditioned filter gives A_t = PAF(O_t, I_SD, I_inpaint, goal text);
   A_t goes into the **alignment memory** (:mod:`vista_mani.agents.vista.alignment_memory`, log-odds
   with negative evidence), so that places out of view keep what the filter saw there. The
   localizer's map L_t feeds the goal map (:mod:`vista_mani.agents.nav.goal_map`), as in ``cow``.
4. **Reasoning** over explore / approach / verify / stop
   (:mod:`vista_mani.agents.vista.reasoning`): *stop* -- when the goal map verifies an instance at
   close range, stage 2 checks it with the crop verifier (else A_t and the memory): accept, look
   closer, reject; Stop happens only when stage 3 chooses it, facing the instance; *approach* --
   which goal-map instance to go for, or to keep exploring (one the filter looked at and did not
   align with is set aside); *explore* -- which of the four nearest frontiers, from A_t's peak in
   each direction, the memory near it, the immediate goal seen near it (dynamic mode),
   commonsense, distance and continuity. Stage 1 grounds the weights in the mode: static follows
   the final goal's alignment, dynamic the immediate goal and the priors of where it is likely.
5. The CoW stack turns the choice into discrete actions.

Ablations: ``imagination=false`` (blank imagined inputs, no immediate goal, no s_t: the scheduler
has nothing to choose), ``filter=false`` (no A_t, no memory: stage 2 has the localizer alone),
``ais=false`` (always dynamic), ``cot=false`` (raw cues, fixed weights, no verification, so no
crop verifier either: Stop whenever the localizer verifies). :meth:`VistaPolicy.episode_trace` returns the per-step record
(mode, u_t, s_t, captions, attention summary, every decision with its verdicts and CoT text,
action, per-stage latency) that the runner writes to ``traces/<episode>.jsonl``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from vista_mani.agents.api import PolicyOptionError, TaskSpec
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.nav.frontier import Frontier, FrontierContext
from vista_mani.agents.nav.goal_map import CANDIDATE, FrameEvidence, GoalInstance
from vista_mani.agents.nav.mapping import Pose2D
from vista_mani.agents.vista.ais import ImaginationScheduler, resolve_thresholds
from vista_mani.agents.vista.alignment_memory import AlignmentMemory
from vista_mani.agents.vista.captions.template import TemplateCaptioner
from vista_mani.agents.vista.components import (
    build_filter,
    build_imaginer,
    build_reasoner,
    build_verifier,
)
from vista_mani.agents.vista.immediate import furniture_points, searched_furniture
from vista_mani.agents.vista.last_resort import LastResort
from vista_mani.agents.vista.leads import LEAD_ID, Leads
from vista_mani.agents.vista.overlay import overlay_panels
from vista_mani.agents.vista.perception import (
    ImagineAndAlign,
    StageTimer,
    VistaPerception,
    as_rgb8,
    describe_attention,
    direction_peak,
    filter_agreement,
)
from vista_mani.agents.vista.reach import Reach
from vista_mani.agents.vista.reasoning.base import (
    CLOSER,
    EXPLORE,
    STOP,
    Candidate,
    ReasoningInput,
)
from vista_mani.agents.vista.route_goal import route_immediate
from vista_mani.agents.vista.trace_row import trace_row
from vista_mani.envs.actions import MOVE_AHEAD
from vista_mani.envs.actions import STOP as STOP_ACTION

REASK_STEPS = 8
"""An approach decision stands this many steps unless the goal map's instances change."""
SET_ASIDE_STEPS = 40
"""An instance that stage 2 rejects for approach is set aside for this many steps."""
ALIGN_TURNS = 3
"""At most this many turns / tilts towards one instance before Stop (no oscillation)."""
ROUTE_REASONER_WEIGHT = 100.0
"""The route follower's ``base_weight`` under VISTA: the reasoner decides, the follower's route
cost only breaks ties. Chosen on the first 24 TRAIN routes: SR 19/24 against 20/24 with the follower
deciding, but there imagination and AIS changed 0 and 1 of 12 routes, here 11 and 8 of 24."""


class VistaPolicy(CowPolicy):
    """The VISTA agent (see the module docstring).

    Options: ``imagination``, ``filter``, ``ais``, ``cot`` (ablations, default true);
    ``reasoner`` (``rules`` / ``hf`` / ``openai``) with ``reasoner_path``, ``reasoner_lora``,
    ``reasoner_url``, ``reasoner_model``; ``imagination_backend`` (``diffusion`` / ``retrieval`` /
    ``sd15``) with ``imagination_path`` and ``imagine_steps`` (DDIM steps of the diffusion backend,
    default 8; the models page measures 20); ``tau_u``, ``tau_s`` (AIS thresholds, calibrated on
    train episodes), ``inpaint_every``, ``paf_weights``, ``filter_precision`` (``int8`` or
    ``fp32``; default int8 for the shipped filter, fp32 with ``paf_weights``), ``reject_support``
    (the ``rules`` reasoner's stage-2 rejection level: filter support below it rejects),
    ``verifier`` (stage 2's crop verifier: ``learned``, ``clip`` with ``verifier_path=DIR``, or
    ``none``) with ``verifier_accept`` / ``verifier_reject`` (its p(goal) levels), ``last_resort``
    (:mod:`.last_resort`), ``leads`` (:mod:`.leads`), ``reach`` (:mod:`.reach`), ``zoom`` (the
    localizer's 2x look at the frame's centre, :mod:`vista_mani.agents.localizers.zoom`),
    ``threshold`` (the localizer's evidence threshold, default: calibrated), ``commonsense``
    (ESC-style evidence as a reasoner cue and the immediate goal's landmarks), ``seed``; R2R:
    ``route`` and ``parser`` as in ``cow``.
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
        inpaint_every: int = 16,
        imagine_steps: int = 8,
        paf_weights: str | None = None,
        filter_precision: str | None = None,
        reject_support: float | None = None,
        verifier: str = "learned",
        verifier_path: str | None = None,
        verifier_accept: float | None = None,
        verifier_reject: float | None = None,
        last_resort: bool = True,
        leads: bool = False,
        reach: bool = True,
        zoom: bool = True,
        threshold: float | None = None,
        commonsense: bool = True,
        seed: int = 0,
        spin_steps: int = 12,
        stop_distance: float = 0.95,
        approach_distance: float = 0.8,
        route: bool = True,
        parser: str = "learned",
    ) -> None:
        super().__init__(
            localizer="learned",
            threshold=threshold,
            commonsense=False,
            spin_steps=spin_steps,
            stop_distance=stop_distance,
            approach_distance=approach_distance,
            route=route,
            parser=parser,
        )
        # routes: the reasoner owns the frontier choice; the follower's own cost only breaks ties
        self.route_config = replace(self.route_config, base_weight=ROUTE_REASONER_WEIGHT)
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
        self.localizer = VistaPerception(self._perceive, zoom=bool(zoom))
        self.reasoner = build_reasoner(
            reasoner,
            reasoner_path,
            reasoner_lora,
            reasoner_url,
            reasoner_model,
            reject_support,
            verifier_accept=verifier_accept,
            verifier_reject=verifier_reject,
        )
        self.verifier = build_verifier(verifier, verifier_path)
        self.last_resort = LastResort(bool(last_resort))
        self.leads = Leads(bool(leads) and self.use_cot)  # a "look closer" is a stage-2 verdict
        self.reach = Reach(bool(reach) and self.use_cot, stop_distance=stop_distance)
        self.captioner = TemplateCaptioner(localizer=self.localizer.text)
        self.alignment: ImagineAndAlign | None = None
        self.memory: AlignmentMemory | None = None
        if self.use_imagination or self.use_filter:
            paf, paf_threshold = build_filter(paf_weights, filter_precision)
            imaginer = None
            if self.use_imagination:
                imaginer = build_imaginer(imagination_backend, imagination_path, imagine_steps)
            self.alignment = ImagineAndAlign(
                paf, paf_threshold, self.timer, imaginer, self.captioner, self.seed
            )
            if self.use_filter:
                self.memory = AlignmentMemory(threshold=paf_threshold)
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
        self.last_resort.reset(task.max_steps)
        self.leads.reset()
        self.reach.reset(self.step_size)  # the preset's step
        if self.alignment is not None:
            self.alignment.reset()
        if self.memory is not None:
            self.memory.reset()
        self._attention: np.ndarray | None = None  # A_t (None without a filter)
        self._attention_text = ""
        self._evidence: np.ndarray | None = None  # L_t, the localizer's map
        self._rgb8: np.ndarray | None = None  # this frame, for the crop verifier
        self._immediate: tuple[str, str] = ("", "")  # (furniture, caption) of dynamic mode
        self._decisions: list[dict] = []  # this step's reasoner calls
        self._frontier_input: ReasoningInput | None = None
        self._candidates_xy: list[tuple[float, float]] = []
        self._chosen_xy: tuple[float, float] | None = None
        self._approach_key: tuple | None = None
        self._approach_t = -REASK_STEPS
        self._approach_choice: int | None = None  # instance id, or None = explore
        self._closer: dict[int, int] = {}  # "look closer" verdicts per instance
        self._aligned: dict[int, int] = {}  # turns towards an instance before a stop decision
        self._trace: list[dict] = []

    @property
    def caption(self) -> str:
        return self.alignment.caption if self.alignment is not None else ""

    def episode_trace(self) -> list[dict]:
        return self._trace

    def video_overlay(self) -> tuple[list[tuple[str, np.ndarray]], list[str]]:
        """The last decision's images (I_SD, I_inpaint, A_t) and text for ``--video``."""
        return overlay_panels(
            self.alignment, self._attention, self._attention_text, self.caption, self._trace
        )

    def act(self, observation: dict) -> int:
        t0 = time.perf_counter()
        self.timer.clear()
        self._decisions = []
        self._frontier_input = None
        action = super().act(observation)
        self._trace.append(trace_row(self, action, time.perf_counter() - t0))
        return action

    # --------------------------------------------------------------- perception
    def _perceive(self, obs: dict) -> np.ndarray:
        """Steps 1-3 of the module docstring; returns L_t for the goal map."""
        pose = self.tracker.pose
        evidence = self.timer.run("localizer", self.localizer.text.relevance, obs)
        self._evidence, self._rgb8 = evidence, as_rgb8(obs["rgb"])
        if self.commonsense_cue is not None:
            self.timer.run("commonsense", self.commonsense_cue.observe, obs, pose, self.map)
        mode = self.ais.update((pose.x, pose.y), self._blocked_streak)
        if self.alignment is None:
            self._attention, self._attention_text = None, ""
            return evidence
        refresh = self.alignment.imagines and self.ais.refresh_due(
            self.t, self.inpaint_every, self.alignment.inpainted is not None
        )
        rf = self.route_follower
        if rf is not None and self.alignment.imagines and mode == "dynamic":
            # a route: the current sub-instruction's place; a new one redraws the imagination
            imm = route_immediate(
                rf.steps, rf.progress.index, self.captioner.priors["room_of_furniture"]
            )
            if imm != self._immediate:
                refresh = refresh or bool(imm[1])
                self._immediate = imm
            rf.watch([self._immediate[0]])
        elif rf is not None:
            rf.watch([])
        elif self.alignment.imagines and mode == "dynamic" and (refresh or not self._immediate[1]):
            # the immediate goal itself ("a kitchen with a counter"): the modes imagine apart
            self._immediate = self.captioner.immediate(
                self.goal,
                self.category,
                exclude=searched_furniture(self.commonsense_cue, self.ais.positions),
            )
        attention, similarity = self.alignment.attend(
            self._rgb8,
            evidence.shape,
            self.goal,
            self.category,
            mode,
            refresh,
            self._immediate[1] if mode == "dynamic" else "",
        )
        if similarity is not None:
            self.ais.similarity = similarity
        if not self.use_filter:  # the encoder still gives s_t; A_t reaches no decision
            self._attention, self._attention_text = None, ""
            return evidence
        self._attention = attention
        self._attention_text = describe_attention(attention, self.alignment.threshold)
        where = (obs["depth"], obs["intrinsics"], obs["camera_pose"], pose)
        self.timer.run("memory", self.memory.update, attention, *where)
        return evidence

    def _agreement(self) -> float:
        """The share of the detected pixels that A_t (dilated) marks; -1: no filter or detection."""
        if self._attention is None or self._evidence is None:
            return -1.0
        det = self._evidence >= self.threshold
        if not det.any():
            return -1.0
        return filter_agreement(self._attention, det, self.alignment.threshold)

    def _verified(self, obs_rgb: np.ndarray | None, inst_id: int, ev: FrameEvidence) -> float:
        """The crop verifier's p(goal) for the instance's detected component (-1: none, no verifier)."""
        if self.verifier is None or self.category is None or obs_rgb is None:
            return -1.0
        own = ev.pixel_rc[ev.owner == inst_id]
        mask = self._evidence >= self.threshold
        p = self.timer.run("verifier", self.verifier.score, obs_rgb, mask, self.category, own)
        return -1.0 if p is None else float(p)

    def _memory_support(self, inst: GoalInstance) -> float:
        """The alignment memory's mean probability over the instance's cells; -1: no memory, or no
        cell ever in the filter's view (``support`` is exactly 0 then, > 0 for a seen cell)."""
        if self.memory is None:
            return -1.0
        s = float(self.memory.support(inst.xy, 0.15))
        return s if s > 0.0 else -1.0

    # ------------------------------------------------------------------ reasoning
    def _call(self, inp: ReasoningInput) -> Any:
        t0 = time.perf_counter()
        out = self.reasoner.reason(inp, cot=self.use_cot)
        self.timer.add("reason", time.perf_counter() - t0)
        self.ais.entropy = out.entropy()
        self._decisions.append(
            {
                "decision": inp.decision,
                "choice": out.choice,
                "verdicts": dict(out.verdicts),
                "probs": {k: round(v, 4) for k, v in out.probs.items()},
                "text": out.text,
            }
        )
        return out

    def _input(self, decision: str, candidates: list[Candidate], map_text: str) -> ReasoningInput:
        return ReasoningInput(
            instruction=self.instruction,
            candidates=tuple(candidates),
            attention=self._attention_text,
            map=map_text,
            history=tuple(str(x["action"]) for x in self._trace[-5:]),
            mode=self.ais.mode,
            caption=self.caption,
            decision=decision,
            immediate=self._immediate[0] if self.ais.mode == "dynamic" else "",
        )

    def _stop_action(self, evidence: FrameEvidence, pose: Pose2D, horizon: float) -> int | None:
        """The *stop* decision, after stage 2 checked the verified instance. Stage 3 stops only
        facing it (a verified goal at the frame's edge fails the visibility test): an *accept*
        off-centre first turns / tilts to it; a first *closer* looks again facing it, from here,
        before trying another viewpoint (``cot=false``: Stop at once, as ``cow``)."""
        verifying = (
            i
            for i in self.goal_map.targets(pose)
            if self._active(i) and self.goal_map.verify(i.id, evidence, pose)
        )
        inst = next(verifying, None)
        if inst is None:
            return None
        agree, mem = self._agreement(), self._memory_support(inst)
        verifier = self._verified(self._rgb8, inst.id, evidence)
        dist = float(evidence.instance_nearest.get(inst.id, inst.distance(pose)))
        attempts = self._closer.get(inst.id, 0)
        stop = Candidate(
            STOP,
            f"stop at the instance {dist:.2f} m away ({evidence.instance_pixels.get(inst.id, 0)} "
            f"pixels; filter agreement {agree:.2f}, memory {mem:.2f}, verifier {verifier:.2f})",
            (
                ("distance_m", dist),
                ("pixels", float(evidence.instance_pixels.get(inst.id, 0))),
                ("agreement", agree),
                ("memory", mem),
                ("verifier", verifier),
                ("attempts", float(attempts)),
            ),
            kind="stop",
        )
        closer = Candidate(CLOSER, "look again from closer or from another viewpoint", (), "closer")
        out = self._call(self._input("stop", [stop, closer], f"step {self.t}"))
        if inst.id == self.last_resort.active:  # the budget ends: Stop here rather than time out
            out = replace(out, choice=STOP, verdicts={STOP: "accept"})
            self._decisions[-1].update(choice="STOP (last resort)", verdicts=out.verdicts)
        turns = self._aligned.get(inst.id, 0)
        face = self._face(inst, pose, horizon) if self.use_cot and turns < ALIGN_TURNS else None
        if face is not None and out.verdicts.get(STOP) != "reject":
            self._aligned[inst.id] = turns + 1
            self._closer[inst.id] = attempts + int(out.choice != STOP)
            self._target_id = inst.id
            self._decisions[-1]["choice"] = f"face the instance, then {out.choice}"
            return face
        if out.choice == STOP:
            if self.reach.step_in(inst.id, evidence, pose, self.map, self.planner):
                self._decisions[-1]["choice"] = f"step in, then STOP ({self.reach.why})"
                return MOVE_AHEAD
            return STOP_ACTION
        if out.verdicts.get(STOP) == "reject":
            self.goal_map.reject(inst.id)
            self.last_resort.note_reject(inst.id, verifier)
            self._drop_target()
        else:
            self._closer[inst.id] = attempts + 1
            self._target_id = inst.id
            self._failed_look(inst, pose)  # this viewpoint is used up: approach from another
        return None

    def _choose_target(self, pose: Pose2D) -> GoalInstance | None:
        """Stage 3 of an *approach* decision: an instance to go for, or None (keep exploring)."""
        late = self.last_resort.due(self.t, self.goal_map, pose)  # restores a rejected instance
        if late is not None:
            self._suspended_until.pop(late, None)  # a restored instance is not set aside
        pool = [i for i in self.goal_map.targets(pose) if self._active(i)]
        if self.config.approach_candidates:
            pool += [i for i in self.goal_map.candidates(pose) if self._active(i)]
        pool = pool[:4]
        if not pool:
            self._approach_key = None
            return self._follow_lead()
        key = tuple((i.id, i.state) for i in pool)
        fresh = key == self._approach_key and self.t - self._approach_t < REASK_STEPS
        valid = self._approach_choice is None or self._approach_choice in {i.id for i in pool}
        if not (fresh and valid):
            self._approach_key, self._approach_t = key, self.t
            self._approach_choice = self._decide_approach(pool, pose)
        if self.last_resort.active in {i.id for i in pool}:
            self._approach_choice = self.last_resort.active
        pick = next((i for i in pool if i.id == self._approach_choice), None)
        if pick is None:
            return None
        self.leads.note(pick)
        self._retarget(pick)
        return pick

    def _retarget(self, inst: GoalInstance) -> bool:
        """Make ``inst`` the target; True when it is a new one (no viewpoints tried yet)."""
        if inst.id == self._target_id:
            return False
        self._target_id = inst.id
        self._viewpoints, self._exploit_steps, self._glanced = [], 0, False
        self.follower.clear()
        return True

    def _follow_lead(self) -> GoalInstance | None:
        """No instance to approach: where a forgotten one was, to look closely (:mod:`.leads`)."""
        lead = self.leads.pursue(self.goal_map, self.t)
        if lead is not None and self._retarget(lead):
            text = "the instance I went to look at closely was forgotten: look where it was"
            self._decisions.append(dict(decision="approach", choice="LEAD", verdicts={}, text=text))
        return lead

    def _suspend(self, inst: GoalInstance) -> None:
        if inst.id != LEAD_ID:
            return super()._suspend(inst)
        self._failed_look(inst, self.tracker.pose)  # a lead is dropped, never set aside for later

    def _failed_look(self, inst: GoalInstance, pose: Pose2D) -> bool:
        if inst.id != LEAD_ID:
            return super()._failed_look(inst, pose)
        self.leads.done()  # faced it from close by and nothing was detected
        self._drop_target()
        return True

    def _decide_approach(self, pool: list[GoalInstance], pose: Pose2D) -> int | None:
        cands, by_key = [], {}
        for k, inst in zip("ABCD", pool, strict=False):
            f = self._memory_support(inst)
            d = inst.distance(pose)
            state = "confirmed" if inst.state != CANDIDATE else "unconfirmed"
            cands.append(
                Candidate(
                    k,
                    f"{state} goal instance {d:.1f} m away, seen in {inst.frames_seen} frames, "
                    f"filter support {f:.2f}",
                    (
                        ("confirmed", float(inst.state != CANDIDATE)),
                        ("logodds", float(inst.peak)),
                        ("filter", f),
                        ("frames", float(inst.frames_seen)),
                        ("distance_m", d),
                        ("previous", float(inst.id == self._target_id)),
                    ),
                    kind="instance",
                )
            )
            by_key[k] = inst
        cands.append(Candidate(EXPLORE, "keep exploring the frontiers", (), kind="explore"))
        out = self._call(self._input("approach", cands, f"{len(pool)} instances; step {self.t}"))
        for k, verdict in out.verdicts.items():
            if verdict == "reject" and k in by_key:  # the filter looked and saw no goal there
                self._suspended_until[by_key[k].id] = self.t + SET_ASIDE_STEPS
        return by_key[out.choice].id if out.choice in by_key else None

    def _reason(self, frontiers: Sequence[Frontier], ctx: FrontierContext) -> list[float]:
        """The *explore* decision: the explorer's frontier scorer."""
        cands = []
        keys = "ABCD"
        rf = self.route_follower
        immediate = np.zeros((0, 2))
        if self.ais.mode == "dynamic" and self._immediate[0]:
            immediate = (
                rf.place_points(self._immediate[0])
                if rf is not None
                else furniture_points(self.commonsense_cue, self._immediate[0])
            )
        for k, f in zip(keys, frontiers[:4], strict=False):
            att = (
                direction_peak(self._attention, f.bearing_deg)
                if self._attention is not None
                else 0.0
            )
            ev = (
                direction_peak(self._evidence, f.bearing_deg) if self._evidence is not None else 0.0
            )
            mem = self.memory.peak_near(f.centroid_xy, 1.5) if self.memory is not None else 0.0
            cs = self.commonsense_cue.semantic_score(f.centroid_xy) if self.commonsense_cue else 0.0
            near_imm = float(
                len(immediate) > 0
                and float(np.min(np.hypot(*(immediate - np.asarray(f.centroid_xy)).T))) < 2.0
            )
            prev = 0.0
            if self._chosen_xy is not None:
                prev = float(np.min(np.hypot(*(f.cells_xy - np.asarray(self._chosen_xy)).T)) < 0.5)
            # a route: the metres the current sub-instruction adds to the frontier's distance
            # (off the route heading, back in the room the route left), as the follower counts them
            route = rf.route_cost(f.centroid_xy, ctx.agent_xy) if rf is not None else 0.0
            side = "ahead" if abs(f.bearing_deg) < 30 else "left" if f.bearing_deg > 0 else "right"
            desc = (
                f"frontier {f.distance:.1f} m away, {side} ({f.bearing_deg:+.0f} deg), "
                f"attention {att:.2f}, memory {mem:.2f}, text evidence {ev:.2f}, "
                f"commonsense {cs:+.1f}"
                + (f", near the {self._immediate[0]}" if near_imm else "")
                + (", current route" if prev else "")
                + (f", {route:.1f} m off the route" if rf is not None else "")
            )
            cands.append(
                Candidate(
                    k,
                    desc,
                    (
                        ("attention", att),
                        ("evidence", ev),
                        ("memory", mem),
                        ("commonsense", cs),
                        ("immediate", near_imm),
                        ("distance_m", f.distance),
                        ("previous", prev),
                        ("route_cost_m", route),
                    ),
                )
            )
        inp = self._input("explore", cands, f"{len(frontiers)} frontiers; step {self.t}")
        out = self._call(inp)
        self._frontier_input = inp
        self._candidates_xy = [tuple(map(float, f.goal_xy)) for f in frontiers[: len(cands)]]
        i = keys.index(out.choice) if out.choice in keys[: len(cands)] else 0
        self._chosen_xy = frontiers[i].goal_xy
        scores = [-1.0 - r for r in range(len(frontiers))]
        for j, c in enumerate(cands):
            scores[j] = out.probs.get(c.key, 0.0)
        scores[i] = 2.0
        return scores
