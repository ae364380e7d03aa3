"""Write ``docs/models.md`` from the shipped model cards (``vista_mani/data/models/*.json``) and the
val measurements of ``vista-mani results imagination``, so the document always matches the files."""

from __future__ import annotations

import json
from pathlib import Path

from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES
from vista_mani.envs.scenes.spec import FURNITURE_TYPES, TARGET_CATEGORIES
from vista_mani.eval.pages.models_paf import (
    int8_section,
    measured_with_other_filter,
    paf_label,
    paf_replay_command,
    paf_reproduce_lines,
    paf_section,
    paf_trained_on,
)
from vista_mani.eval.pages.models_verifier import verifier_section
from vista_mani.eval.pages.tables import (
    format_number,
    format_percent,
    table_header,
    table_row,
)
from vista_mani.eval.results import atomic_write_text
from vista_mani.paths import model_file

#: imaginers in the quality table, with a note on what their images are
IMAGINER_ROWS = (
    ("diffusion", ""),
    ("retrieval", " (retrieved TRAIN views: in the classifier training distribution)"),
)


def replay_command(subcommand: str, card: dict) -> str:
    """The command that reproduces a model card's weights: its schedule, its thread count, no wall
    clock, and ``--stop-at`` when the original run was cut by its time limit."""
    tc = card["train_config"]
    stop = f" --stop-at {card['steps']}" if "time limit" in str(card.get("stop")) else ""
    return (
        f"vista-mani train {subcommand} --steps {tc['steps']} --threads {tc['threads']} "
        f"--time-limit-min 0{stop}"
    )


def verifier_selection_commands(card: dict) -> list[str]:
    """The cross-style runs whose cards chose the verifier's ``recolour`` share (its
    ``recolour_selection``), one ``vista-mani train verifier`` line each."""
    sel, out = card.get("recolour_selection") or [], []
    for e in sel:
        try:  # the cross-style run's own schedule (it may differ from the shipped one's)
            own = json.loads(Path(e["card"]).read_text())["train_config"]
        except (OSError, ValueError, KeyError):  # else the schedule the entry recorded
            own = e.get("train_config") or {}
        tc = card["train_config"] | {k: own[k] for k in ("steps", "threads") if k in own}
        out.append(
            f"vista-mani train verifier --steps {tc['steps']} --threads {tc['threads']} "
            f"--time-limit-min 0 --recolour {e['recolour']} --unseen-styles "
            f"{' '.join(e['unseen_styles'])} --out {Path(e['card']).with_suffix('.pt')} "
            f"--work runs/verifier_style_check/work_{e['recolour']}"
        )
    return out


def verifier_data_commands(card: dict) -> list[str]:
    """The ``vista-mani data verifier`` line of each data folder the verifier card names: the one
    the card recorded, else rebuilt from the folder's episode ids (category count, episode index,
    held-out, repainted, reshaped)."""
    tc = card["train_config"]
    recorded = (card.get("data") or {}).get("commands") or {}
    out = []
    for folder in (*as_folders(tc["data"]), *as_folders(tc["heldout_data"])):
        if folder in recorded:
            out.append(recorded[folder])
            continue
        ids = verifier_manifest_ids(folder)
        if not ids:
            out.append(f"vista-mani data verifier --out {folder}  # (its manifest is not here)")
            continue
        apts = {i[: len("train_000")] for i in ids}
        out.append(
            verifier_data_command(
                folder,
                heldout="train_000" in apts,
                episode=int(ids[0].split("~")[0][-2:]),
                per_apartment=len(ids) // max(1, len(apts)),
                repaint=ids[0].endswith("~repaint"),
                reshape=ids[0].endswith("~reshape"),
            )
        )
    return out


def verifier_data_command(
    out: str, heldout: bool, episode: int, per_apartment: int, repaint: bool, reshape: bool = False
) -> str:
    """The ``vista-mani data verifier`` line with these options (also what the data command writes
    into its folder's manifest, for the card)."""
    flags = [f"--out {out}"] + (["--heldout"] if heldout else [])
    flags += [f"--episode {episode}", f"--per-apartment {per_apartment}"]
    flags += (["--repaint"] if repaint else []) + (["--reshape"] if reshape else [])
    return "vista-mani data verifier " + " ".join(flags)


def as_folders(value: str | list | tuple) -> tuple[str, ...]:
    """A card's data field: one folder (cards written before several were allowed) or several.
    (The trainer's twin is :func:`vista_mani.offline.verifier_data.as_folders`; pages may not
    import ``offline``.)"""
    return (value,) if isinstance(value, str) else tuple(value)


def verifier_manifest_ids(folder: str) -> list[str]:
    try:
        return list(json.loads((Path(folder) / "manifest.json").read_text())["episodes"])
    except (OSError, ValueError, KeyError):
        return []


def verifier_replay_command(card: dict) -> str:
    """:func:`replay_command` with the card's data folders."""
    tc = card["train_config"]
    data = " ".join(as_folders(tc["data"]))
    held = " ".join(as_folders(tc["heldout_data"]))
    return (
        f"{replay_command('verifier', card)} --recolour {tc.get('recolour', 0.0)} "
        f"--data {data} --heldout-data {held}"
        + (f" --channels {' '.join(map(str, tc['channels']))}" if tc.get("channels") else "")
    )


RESTART_LOSS_RISE = 1.05
"""A resumed run with a longer ``--steps`` stretches the cosine, so the learning rate jumps back up
and the next evaluation's mean training loss rises; a rise by this factor marks a chunk boundary
(an ordinary evaluation-to-evaluation rise of the shipped cards is <= 1 %)."""


def resume_chunks(card: dict) -> list[int]:
    """The ``--steps`` of each chunk of a resumable run, read from the card's history (the card
    records only the last schedule): the evaluations after which the loss rose by
    ``RESTART_LOSS_RISE``, then ``train_config.steps``."""
    h = card.get("history", [])
    pairs = zip(h[:-1], h[1:], strict=True)
    cuts = [a["step"] for a, b in pairs if b["loss"] > RESTART_LOSS_RISE * a["loss"]]
    return cuts + [card["train_config"]["steps"]]


def semantic_replay_commands(card: dict) -> list[str]:
    """``vista-mani train semantic`` once per chunk (``--resume`` after the first), with the card's
    thread count and no wall clock; the card's ``reproduce`` (chunks joined by ``&&``) wins."""
    if card.get("reproduce"):
        return [c.strip() for c in str(card["reproduce"]).split("&&")]
    tc, chunks = card["train_config"], resume_chunks(card)
    stop = f" --stop-at {card['steps']}" if "time limit" in str(card.get("stop")) else ""
    return [
        f"vista-mani train semantic{' --resume' if i else ''} --steps {n} --threads "
        f"{tc['threads']} --time-limit-min 0{stop if i == len(chunks) - 1 else ''}"
        for i, n in enumerate(chunks)
    ]


def _card(name: str) -> dict:
    p = model_file(name)
    return json.loads(p.read_text()) if p.is_file() else {}


def write_models_md(path: str | Path, res: dict) -> str:
    sem, loc, dif, paf = (
        _card("localizer_semantic.json"),
        _card("localizer_learned.json"),
        _card("imagination_diffusion.json"),
        _card("paf.json"),
    )
    lines = [
        "# Models shipped with vista-mani",
        "",
        "Generated by `vista-mani results imagination` from the model cards in "
        "`vista_mani/data/models/*.json` and the measurements in "
        "`vista_mani/data/models/imagination_measurements.json`. Every val number below was "
        "measured on frames of the 15 VAL apartments, which no model saw in training or tuning; "
        "checkpoints and thresholds were chosen on held-out TRAIN apartments (their numbers are "
        "labelled so). Machine: 2 CPU cores, no GPU.",
        "",
        *table_header(
            ["model", "file", "size", "parameters", "trained on", "steps", "training time"]
        ),
    ]
    for label, c, cmd in (
        ("localizer v2 (`learned`)", sem, "train semantic"),
        ("localizer v1 (`learned_text`)", loc, "train localizer"),
        ("diffusion imaginer", dif, "train imagination"),
        (paf_label(paf) if paf else "Perceptual Alignment Filter", paf, "train paf"),
        ("crop verifier", _card("crop_verifier.json"), "train verifier"),
    ):
        if not c:
            lines.append(f"| {label} | not trained yet (`vista-mani {cmd}`) | | | | | |")
            continue
        lines.append(
            table_row(
                [
                    label,
                    f"`{Path(c['weights']).name}`",
                    f"{c['weights_bytes'] / 1e6:.2f} MB",
                    f"{c['parameters']:,}",
                    paf_trained_on(c),
                    f"{c['steps']} (best {c['best_step']})",
                    f"{c['train_minutes']} min ({c['stop']})",
                ]
            )
        )
    lines += [
        "",
        "## Reproducing the shipped weights",
        "",
        "```bash",
    ]
    sem_cmds = semantic_replay_commands(sem) if sem else []
    if sem:
        data_dir = sem.get("data", {}).get("dir", "runs/semantic_data")
        lines += [f"vista-mani data semantic                     # {data_dir} (train + val)"]
        lines += sem_cmds
        if model_file("localizer_colors.json").is_file():
            lines += ["vista-mani train colors                      # localizer_colors.json (30 s)"]
    lines += ["vista-mani data imagine --workers 2          # runs/imagination_data (train + val)"]
    if dif:
        lines.append(replay_command("imagination", dif))
    if paf:
        lines += paf_reproduce_lines(paf)
    if _card("paf_int8.json"):
        lines += ["python -m vista_mani.offline.paf_quantize    # paf_int8.pt, the int8 filter"]
    ver = _card("crop_verifier.json")
    if ver:
        lines += [
            *verifier_data_commands(ver),
            *verifier_selection_commands(ver),
            verifier_replay_command(ver),
        ]
    lines += [
        "vista-mani results imagination               # this page, the contact sheet",
        "```",
        "",
    ]
    if len(sem_cmds) > 1:
        chunks = resume_chunks(sem)
        lines += [
            f"Localizer v2 was trained in {len(sem_cmds)} chunks of one resumable run; a "
            "`--resume` with a longer `--steps` stretches the cosine schedule from where the run "
            "stands, so a replay needs the same chunks. The card keeps only the last schedule; "
            f"the earlier ends ({', '.join(str(c) for c in chunks[:-1])}) are the evaluations "
            "after which the mean training loss rose by "
            f"{round(100 * (RESTART_LOSS_RISE - 1))} % or more (the learning rate jumped back up)."
            if not sem.get("reproduce")
            else f"Localizer v2 was trained in {len(sem_cmds)} chunks of one resumable run "
            "(the card's `reproduce`).",
            "",
        ]
    lines += [
        "Training is deterministic for a seed and a thread count (tests/test_vista_modules.py checks "
        "that an interrupted and resumed run gives bit-identical weights). `--stop-at N` replays a run "
        "that a wall-clock limit cut at step N with the same learning-rate schedule.",
        "",
    ]
    current = {
        "localizer v2": (sem, " && ".join(sem_cmds)),
        "localizer v1": (loc, replay_command("localizer", loc) if loc else ""),
        "diffusion imaginer": (dif, replay_command("imagination", dif) if dif else ""),
        "Perceptual Alignment Filter": (paf, paf_replay_command(paf) if paf else ""),
        "crop verifier": (ver, replay_command("verifier", ver) if ver else ""),
    }
    lines += _reproductions(current)
    if dif:
        mc = dif["model_config"]
        lines += [
            "## Diffusion imaginer (`imagination_backend=diffusion`, the default)",
            "",
            f"A diffusers `UNet2DConditionModel` in pixel space, {mc['image_size']}x{mc['image_size']} "
            f"RGB, channels {mc['block_out_channels']}, cross-attention on MiniLM (all-MiniLM-L6-v2) "
            "embeddings of the caption and of each of its phrases; trained to predict "
            f"`{mc.get('prediction_type', 'epsilon')}` (the clean image when `sample`) over "
            f"{mc['train_timesteps']} noise levels, `{mc['beta_schedule']}` betas; sampled with DDIM "
            "(20 steps) and classifier-free guidance 3.0, both fixed before training and not tuned "
            "(10 % caption dropout in training). "
            "Inpainting uses the same model RePaint-style (known pixels re-imposed at every step). "
            "The masked region is `diffusion.inpaint_mask`: columns 25-75 % and rows 30-90 % of the "
            "view, the region straight ahead. The measurements below use 20 DDIM steps; the `vista` "
            "agent samples with 8 (`imagine_steps`, for speed: one call then takes about 0.3 s on one "
            "core instead of 0.8 s).",
            "",
            f"Data: {dif['data']['train_goals']} train goal views (captions from the scene's ground "
            f"truth), {dif['data']['holdout_goals']} held out (every 10th train apartment) for early "
            f"stopping; best held-out denoising loss {format_number(dif['best_holdout_loss'], 4)}.",
            "",
        ]
    if res:
        ch, real = res["chance"], res["real_val_views"]
        lines += [
            "### Imagination quality on val captions",
            "",
            "Classification accuracy score: a small CNN trained on REAL train goal views classifies "
            "images made from the val captions (goal category over object goals; room type over all "
            "goals). Nearest-view rate: share of val goals whose image is nearer (cosine of the "
            "filter's ResNet-18 encoder) to its own real view than to another goal's (chance 50 %).",
            "",
            *table_header(
                ["images", "category accuracy %", "room accuracy %", "nearest-view rate %"]
            ),
            table_row(
                [
                    "chance (majority class; uniform)",
                    f"{format_percent(ch['category_accuracy'])}; "
                    f"{format_percent(ch['category_uniform'])}",
                    f"{format_percent(ch['room_accuracy'])}; {format_percent(ch['room_uniform'])}",
                    "50.0",
                ]
            ),
            table_row(
                [
                    "real val goal views (the classifier's ceiling)",
                    format_percent(real["category_accuracy"]),
                    format_percent(real["room_accuracy"]),
                    "100.0",
                ]
            ),
        ]
        for backend, note in IMAGINER_ROWS:
            r = res.get(backend)
            if r:
                lines.append(
                    table_row(
                        [
                            f"`{backend}` from val captions{note}",
                            format_percent(r["category_accuracy"]),
                            format_percent(r["room_accuracy"]),
                            format_percent(r["nearest_view_rate"]),
                        ]
                    )
                )
        n = res["real_val_views"]
        lines += [
            "",
            f"n = {n['n_object_goals']} val object goals, {n['n_goals']} val goals.",
            "",
        ]
        sp = res.get("speed", {})
        if sp:
            lines += [
                f"Speed (batch 1, {sp['torch_threads']} torch thread(s), on this CPU): "
                f"{sp['seconds_per_image']} s per imagined image, {sp['seconds_per_inpaint']} s per "
                f"inpainting, {sp['filter_ms']} ms per filter call.",
                "",
            ]
        if measured_with_other_filter(res, paf):
            lines += [
                "These measurements were made with an earlier filter than the shipped one "
                f"(threshold {res['filter']['threshold']}; the shipped filter's is "
                f"{paf['threshold']}): its encoder gave the nearest-view rates, its forward the "
                "filter speed, and it drew the contact sheet. The shipped filter's own cost and "
                "accuracy are in its section below.",
                "",
            ]
    if paf:
        same = sem and sem.get("data", {}).get("manifest_hash") == paf.get("data", {}).get(
            "manifest_hash"
        )
        lines += paf_section(paf, res, sem["model_config"]["image_size"] if same else None)
        lines += int8_section(_card("paf_int8.json"))
    if sem:
        lines += [
            "## Localizer v2 (`localizer=learned`, CoW and VISTA)",
            "",
            f"Closed-set U-Net over {sem['model_config']['num_classes']} classes "
            f"({_class_breakdown(sem)}), {sem['parameters']:,} parameters, per-class thresholds "
            f"chosen on held-out TRAIN apartments{_holdout_iou(sem)}; Pasture descriptions "
            "decomposed into category + colour + size + relations. Val measurements: "
            "docs/localizer.md and docs/baselines.md.",
            "",
            "Zoom (VISTA's default, option `zoom`; `localizer=learned_zoom` for `cow`): the "
            "network sees the frame area-resized to its input, so a small goal across the room is "
            "one or two output cells. A second pass over the frame's central half at the native "
            "input size (a 2x look) is combined with the first by the per-pixel maximum of the "
            "goal's probability; it can only add detections, and the goal map and the close look "
            "still decide what becomes a target (`vista_mani/agents/localizers/zoom.py`). Chosen "
            "on 144 repainted held-out TRAIN episodes (`heldout --per-apartment 12 --episode 4 5 "
            "--repaint`): VISTA SR 88.9 -> 91.7 (8 won, 4 lost; timeouts 7 -> 0, wrong-place "
            "stops 8 -> 11), at the cost of one more forward pass per step. A depth gate (the "
            "zoomed look only at pixels >= 1.5 m) scored 92.4 there and tied on 72 fresh held-out "
            "episodes (`--episode 6`, both 94.4); it was not kept (see docs/results.md).",
            "",
        ]
    if loc:
        v = loc.get("val", {})
        lines += [
            "## Localizer v1 (`localizer=learned_text`)",
            "",
            f"FiLM-conditioned U-Net over MiniLM embeddings, {loc['parameters']:,} parameters, "
            f"threshold {loc['threshold']}; val IoU {format_number(v.get('mean_iou'), 3)}, absent-object false "
            f"positives {format_percent(v.get('negative', {}).get('fpr'))} %. Details: docs/baselines.md.",
            "",
        ]
    lines += verifier_section(_card("crop_verifier.json"))
    lines += [
        "## Real pretrained models from a local path",
        "",
        "None can be downloaded here; each loader is exercised by a test on a tiny random model that "
        "the test builds and saves.",
        "",
        '- Stable Diffusion 1.5 (+ LoRA, + inpainting): `make_imaginer("sd15", path=DIR, '
        "lora=DIR, inpaint_path=DIR)` (tests/test_sd15.py).",
        "- Qwen2-VL captioner: `QwenVLCaptioner(path=DIR)` (tests/test_qwen_captioner.py).",
        "- torchvision ResNet-18 weights for the filter: `vista-mani train paf --resnet-weights "
        "resnet18-f37072fd.pth` (tests/test_vista_modules.py).",
        "- CLIP as VISTA's crop verifier: `--agent-opt verifier=clip --agent-opt "
        "verifier_path=DIR` (tests/test_crop_verifier.py).",
        "",
    ]
    text = "\n".join(lines)
    atomic_write_text(path, text)
    return text


def _class_breakdown(card: dict) -> str:
    """'background, 12 ObjectNav categories, ...' from the classes the card has thresholds for."""
    have = set(card.get("thresholds", {}))
    groups = (
        ("ObjectNav categories", TARGET_CATEGORIES),
        ("uncommon objects", UNCOMMON_CATEGORIES),
        ("furniture types", FURNITURE_TYPES),
    )
    parts = [f"{len(have & set(names))} {what}" for what, names in groups if have & set(names)]
    return ", ".join(["background", *parts])


def _holdout_iou(card: dict) -> str:
    """'' or '; held-out TRAIN mean object IoU x over n classes' from the card's ``holdout_train``."""
    objects = set(TARGET_CATEGORIES) | set(UNCOMMON_CATEGORIES)
    ious = [v["iou"] for k, v in card.get("holdout_train", {}).items() if k in objects]
    if not ious:
        return ""
    mean = sum(ious) / len(ious)
    return f" (held-out TRAIN mean IoU {mean:.3f} over {len(ious)} object classes)"


def _reproductions(current: dict[str, tuple[dict, str]]) -> list[str]:
    """Full replays of the training commands, compared with the shipped weights
    (``scripts/compare_weights.py`` writes ``data/models/reproductions.json``). ``current``: model
    name -> (card, the command that reproduces it now); a replay of another command is of an
    earlier version of that file and is named, not tabled."""
    p = model_file("reproductions.json")
    rows = json.loads(p.read_text()) if p.is_file() else {}
    by_file = {Path(c["weights"]).name: (name, cmd) for name, (c, cmd) in current.items() if c}
    fresh = {
        k: r for k, r in rows.items() if by_file.get(r["shipped"], ("", None))[1] == r["command"]
    }
    replayed = {by_file[r["shipped"]][0] for r in fresh.values()}
    notes = []
    for name, (c, _) in current.items():
        if not c or name in replayed:
            continue
        old = [r for r in rows.values() if r["shipped"] == Path(c["weights"]).name]
        note = f"{name} (`{Path(c['weights']).name}`"
        if old:
            note += (
                f"; the recorded replay, `{old[0]['command']}` of {old[0]['date']}, is of an "
                "earlier version"
            )
        note += ")"
        notes.append(note)
    lines = []
    if fresh:
        lines += [
            "Full replays on this machine, compared tensor by tensor with the shipped file:",
            "",
            *table_header(
                ["model", "command", "time", "equal tensors", "max abs difference", "date"]
            ),
        ]
    for name, r in sorted(fresh.items()):
        t = f"{r['minutes']:.1f} min" if r.get("minutes") is not None else "-"
        lines.append(
            table_row(
                [
                    f"{name} (`{r['shipped']}`)",
                    f"`{r['command']}`",
                    t,
                    f"{r['tensors_equal']} / {r['tensors']}"
                    + (
                        ""
                        if "thresholds_equal" not in r
                        else ", thresholds " + ("equal" if r["thresholds_equal"] else "differ")
                    ),
                    f"{r['max_abs_diff']:.3g}",
                    r["date"],
                ]
            )
        )
    if fresh:
        lines.append("")
    if notes:
        lines += [f"No replay of the shipped file on record: {'; '.join(notes)}.", ""]
    return lines
