"""The ``data`` / ``train`` / ``results`` subcommand tables of the ``vista-mani`` CLI: each entry names
the module that defines it, imported only when that subcommand is used (so the CLI stays fast)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LazyCommand:
    """A ``data`` / ``train`` / ``results`` subcommand, imported only when it is the one used (so the
    CLI stays fast): ``module`` defines ``add_arguments(parser)`` and ``run(args) -> int``."""

    module: str
    add_arguments: str
    run: str
    help: str


DATA_COMMANDS: dict[str, LazyCommand] = {
    "cooccurrence": LazyCommand(
        "vista_mani.offline.cooccurrence",
        "add_arguments",
        "cli",
        "object-furniture co-occurrence statistics of the train scenes (commonsense scorer)",
    ),
    "localizer": LazyCommand(
        "vista_mani.offline.localizer_data",
        "add_data_arguments",
        "data_cli",
        "render frames + masks from train/val scenes for localizer v1 (learned_text)",
    ),
    "semantic": LazyCommand(
        "vista_mani.offline.semantic_data",
        "add_data_arguments",
        "data_cli",
        "render agent-view frames + class labels from train/val scenes for localizer v2",
    ),
    "imagine": LazyCommand(
        "vista_mani.offline.imagination_data",
        "add_arguments",
        "cli",
        "render goal views + captions and the alignment filter's observations + masks",
    ),
    "verifier": LazyCommand(
        "vista_mani.offline.verifier_data",
        "add_arguments",
        "cli",
        "crops of the localizer's detections along CoW's train trajectories (crop verifier)",
    ),
}
RESULTS_COMMANDS: dict[str, LazyCommand] = {
    "baselines": LazyCommand(
        "vista_mani.eval.pages.baselines",
        "add_arguments",
        "cli",
        "evaluate the baselines on val ObjectNav and the Pasture splits; write docs/baselines.md",
    ),
    "vista": LazyCommand(
        "vista_mani.eval.pages.vista.command",
        "add_arguments",
        "cli",
        "evaluate VISTA, its ablations and the baselines on the three tasks; write docs/results.md",
    ),
    "localizer": LazyCommand(
        "vista_mani.offline.localizer_measure",
        "add_arguments",
        "cli",
        "IoU / precision / recall / absent-object FP of a localizer on val frames, per category,"
        " Pasture split and distance; write docs/localizer.md",
    ),
    "imagination": LazyCommand(
        "vista_mani.offline.imagination_measure",
        "add_arguments",
        "cli",
        "measure the imagination model and the alignment filter on val; contact sheet",
    ),
}
TRAIN_COMMANDS: dict[str, LazyCommand] = {
    "localizer": LazyCommand(
        "vista_mani.offline.localizer_train",
        "add_train_arguments",
        "train_cli",
        "train the text-conditioned localizer v1 (`localizer=learned_text`)",
    ),
    "semantic": LazyCommand(
        "vista_mani.offline.semantic_train",
        "add_train_arguments",
        "train_cli",
        "train the closed-set localizer v2 (`localizer=learned`) and write its shipped weights",
    ),
    "colors": LazyCommand(
        "vista_mani.offline.color_calibration",
        "add_arguments",
        "cli",
        "fit the learned localizer's per-category colour palettes on train renders (shipped)",
    ),
    "imagination": LazyCommand(
        "vista_mani.offline.diffusion_train",
        "add_arguments",
        "cli",
        "train the small text-conditioned diffusion imaginer (shipped weights)",
    ),
    "paf": LazyCommand(
        "vista_mani.offline.paf_train",
        "add_arguments",
        "cli",
        "train the Perceptual Alignment Filter (shipped weights)",
    ),
    "ais": LazyCommand(
        "vista_mani.offline.ais_calibrate",
        "add_arguments",
        "cli",
        "calibrate the VISTA scheduler's thresholds on train episodes",
    ),
    "reasoner": LazyCommand(
        "vista_mani.offline.reasoner_traces",
        "add_arguments",
        "cli",
        "expert-labelled reasoning traces from train runs; LoRA fine-tune of the hf reasoner",
    ),
    "route-parser": LazyCommand(
        "vista_mani.offline.route_parser_train",
        "add_arguments",
        "cli",
        "train the learned route-instruction parser (R2R sub-instructions; shipped weights)",
    ),
    "verifier": LazyCommand(
        "vista_mani.offline.verifier_train",
        "add_arguments",
        "cli",
        "train the crop verifier (VISTA stage 2's close look at a detection; shipped weights)",
    ),
}
