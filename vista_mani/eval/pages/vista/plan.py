"""Which agents the VISTA page compares, on which splits, with how many episodes each."""

from __future__ import annotations

from dataclasses import dataclass

from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.eval.pages.baselines import LEARNED
from vista_mani.eval.pages.runs import PageAgent
from vista_mani.paths import model_file

ON_ENV, LANG_ENV, R2R_ENV = "VistaObjectNav-v1", "VistaLangObjectNav-v1", "VistaR2R-v1"
R2R_SPLIT = "val_unseen"
PHRASING_SPLIT = "val_unseen_phrasing"
"""val_unseen's routes with instructions in phrasings no train instruction uses (issue 15)."""

#: SPEC §5: R2R val unseen (TL, NE, SR, SPL) as published in the seed paper.
PUBLISHED_R2R: dict[str, tuple[float, float, float, float]] = {
    "VISTA": (13.26, 2.92, 77.8, 68.3),
    "w/o imagination": (12.55, 3.98, 66.7, 61.0),
    "w/o filter": (14.30, 3.42, 68.3, 62.1),
    "w/o AIS": (13.87, 3.27, 73.4, 63.0),
    "w/o CoT": (13.76, 3.18, 71.5, 64.4),
}


def privileged(agent: PageAgent) -> bool:
    return agent.agent == "oracle" or agent.options.get("localizer") == "gt"


VISTA = PageAgent("vista", "VISTA (embedded defaults)", "vista")
ABLATIONS = (
    PageAgent("vista_no_imagination", "VISTA imagination=false", "vista", {"imagination": "false"}),
    PageAgent("vista_no_filter", "VISTA filter=false", "vista", {"filter": "false"}),
    PageAgent("vista_no_ais", "VISTA ais=false (always dynamic)", "vista", {"ais": "false"}),
    PageAgent("vista_no_cot", "VISTA cot=false", "vista", {"cot": "false"}),
)
HF_DIR = "vista_mani/data/models/reasoner_hf"  # written by `vista-mani train reasoner` if it ships
VISTA_HF = PageAgent(
    "vista_hf",
    "VISTA reasoner=hf (shipped tiny LLaMA + LoRA)",
    "vista",
    {"reasoner": "hf", "reasoner_path": f"{HF_DIR}/base", "reasoner_lora": f"{HF_DIR}/lora"},
)


def val_variants() -> tuple[PageAgent, ...]:
    """The ablations, plus the hf reasoner when a fine-tuned one is shipped (val rows only)."""
    shipped = (model_file("reasoner_hf") / "lora").is_dir()
    return ABLATIONS + ((VISTA_HF,) if shipped else ())


COW_LEARNED = PageAgent(
    "cow_learned",
    "CoW + learned localizer",
    "cow",
    dict(LEARNED),
)
RANDOM = PageAgent("random", "random", "random")
BASELINES = (
    COW_LEARNED,
    PageAgent(
        "cow_learned_commonsense",
        "CoW + learned + commonsense (ESC-style)",
        "cow",
        {**LEARNED, "commonsense": "true"},
    ),
    PageAgent("cow_gt", "CoW + ground-truth mask [privileged]", "cow", {"localizer": "gt"}),
    RANDOM,
)
ORACLE = PageAgent("oracle", "oracle [privileged]", "oracle")
R2R_BASELINES = (COW_LEARNED, RANDOM, ORACLE)
SHOWCASE = PageAgent("vista_showcase", "VISTA with --video", "vista")


@dataclass(frozen=True)
class Plan:
    """Episodes per row: VISTA on val, each val ablation, VISTA per Pasture split, on R2R, each R2R
    ablation, and the val episodes re-run with video for the showcase."""

    objectnav: int = 60
    ablation: int = 36
    lang: int = 12
    r2r: int = 24
    r2r_ablation: int = 12
    showcase: int = 2

    def runs(self) -> list[tuple[PageAgent, str, str, int]]:
        """(agent, env, split, episodes) for every evaluation this page needs."""
        out = [(VISTA, ON_ENV, "val", self.objectnav)]
        out += [(a, ON_ENV, "val", self.ablation) for a in val_variants()]
        out += [(b, ON_ENV, "val", max(self.objectnav, self.ablation)) for b in BASELINES]
        for split in LANG_SPLITS:
            out += [(VISTA, LANG_ENV, split, self.lang)]
            out += [(b, LANG_ENV, split, self.lang) for b in BASELINES]
        out += [(VISTA, R2R_ENV, R2R_SPLIT, self.r2r)]
        out += [(a, R2R_ENV, R2R_SPLIT, self.r2r_ablation) for a in ABLATIONS]
        out += [(b, R2R_ENV, R2R_SPLIT, self.r2r) for b in R2R_BASELINES]
        return [r for r in out if r[3] > 0]
