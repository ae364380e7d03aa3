"""The Perceptual Alignment Filter's part of ``docs/models.md``, rendered from its card ``paf.json``.

Why a module of its own: the goal-conditioned filter (card ``format`` 2, weights
``vista_mani.paf/2``) is described by its card alone (configs, data counts, the four variants and the
swap tests on held-out TRAIN and VAL apartments), the older /1 filter by its card plus the
``filter`` block of ``imagination_measurements.json``. Every number printed comes from those files;
the findings ("What this says") are chosen from the numbers by the fixed rules below, so a retrained
filter cannot leave a stale claim on the page.
"""

from __future__ import annotations

from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES
from vista_mani.eval.pages.tables import (
    format_interval,
    format_number,
    format_percent,
    table_header,
    table_row,
)

DETECTION_PIXELS = 10
"""Pixels of the 56x56 map above the threshold that make a detection in ``paf_train.mask_metrics``
and ``swap_metrics`` (eval may not import offline; tests/test_models_page.py checks they agree)."""
NEGLIGIBLE = 0.005
"""An IoU / pixel-F1 difference below this is called negligible (the card has no intervals)."""
CLEAR = 0.02
"""A difference of at least this on every split is called clear."""
FIRES = 0.1
"""An absent-goal false-alarm rate from which the page says the filter "still fires"."""

INIT_SOURCES = {
    "99cc0f89c73bb66276540c632bc0affc852144accee5077f0500c7908d9091d2": (
        "6d3b6bc:vista_mani/data/models/paf.pt",
        "the /1 filter",
    ),
}
"""sha256 of an ``--init-weights`` file (the card's ``init.sha256``) -> the committed file it is
(``git show C:P | sha256sum``) and what it is; the reproduce block restores it with ``git show``."""

VARIANTS = (
    ("full", "full (O_t, I_SD, I_inpaint, text)"),
    ("no_imagination", "imagined inputs blanked (O_t + text)"),
    ("no_text", "text blanked (O_t + imaginations)"),
    ("neither", "both blanked (O_t only)"),
)
SWAPS = (
    ("both", "imagination + text"),
    ("imagination", "imagination only (text fixed)"),
    ("text", "text only (imagination fixed)"),
)
SPLITS = (("holdout_train", "held-out train"), ("val", "val"))


def paf_format(card: dict) -> int:
    """The card's filter format (cards of the /1 filter have no ``format`` field)."""
    return int(card.get("format", 1))


def paf_label(card: dict) -> str:
    """The filter's name in the page's top table."""
    if paf_format(card) >= 2:
        return f"Perceptual Alignment Filter (goal-conditioned, format {paf_format(card)})"
    return "Perceptual Alignment Filter"


def paf_trained_on(card: dict) -> str:
    """The data cell of the top table: the frame data's hash and, for /2, the goal data's key."""
    d = card.get("data", {})
    if "goal_data_key" not in d:
        return f"data {d.get('manifest_hash')}"
    name = str(d.get("dir", "")).rstrip("/").rsplit("/", 1)[-1].removesuffix("_data")
    return f"{name} data {d.get('manifest_hash')}, goal data {d['goal_data_key']}"


def paf_replay_command(card: dict) -> str:
    """The command that reproduces the filter: the card's ``reproduce`` (which names
    ``--init-weights``), else one built from ``train_config``."""
    if card.get("reproduce"):
        return str(card["reproduce"])
    tc = card["train_config"]
    stop = f" --stop-at {card['steps']}" if "time limit" in str(card.get("stop")) else ""
    init = f" --init-weights {tc['init_weights']}" if tc.get("init_weights") else ""
    return (
        f"vista-mani train paf --steps {tc['steps']} --threads {tc['threads']} "
        f"--time-limit-min 0{stop}{init}"
    )


def paf_reproduce_lines(card: dict) -> list[str]:
    """Shell lines for the reproduce block: the init weights restored from git when the card's
    ``init.sha256`` is a known committed file, then the training command."""
    init = card.get("init", {})
    lines = []
    src = INIT_SOURCES.get(str(init.get("sha256")))
    if init.get("file") and src:
        folder = str(init["file"]).rsplit("/", 1)[0]
        lines.append(
            f"mkdir -p {folder} && git show {src[0]} > {init['file']}  # {src[1]}, the start point"
        )
    elif init.get("file"):
        lines.append(f"# --init-weights {init['file']} (sha256 {init.get('sha256')}): not in git")
    cmd = paf_replay_command(card)
    data = card.get("train_config", {}).get("data")
    needs = f"  # needs {data} (`vista-mani data semantic`)" if paf_format(card) >= 2 else ""
    return lines + [cmd + needs]


def measured_with_other_filter(res: dict, card: dict) -> bool:
    """True when ``imagination_measurements.json`` measured a filter other than the shipped one
    (its threshold differs from the card's), so its filter numbers describe an earlier filter."""
    f = res.get("filter") if res else None
    return bool(f and card and f.get("threshold") != card.get("threshold"))


def paf_section(card: dict, res: dict, frame_size: int | None) -> list[str]:
    """The filter's section; ``frame_size`` is the side of the localizer-v2 frames when the
    filter's data are those frames (None: unknown)."""
    if paf_format(card) >= 2:
        return _goal_section(card, res, frame_size)
    return _v1_section(card, res)


# ----------------------------------------------------------------------------- format 2
def _sci(x: float) -> str:
    """2e-4 rather than 0.0002."""
    m, e = f"{x:.0e}".split("e")
    return f"{m}e{int(e)}"


def _n(x: float) -> str:
    return f"{x:g}"


def _threads(n: int) -> str:
    return f"{n} thread" + ("" if n == 1 else "s")


def _goal_section(card: dict, res: dict, frame_size: int | None) -> list[str]:
    mc, tc, d = card["model_config"], card["train_config"], card["data"]
    parts, im, init = d.get("parts", {}), card.get("imagination", {}), card.get("init", {})
    fmt, side = paf_format(card), mc["image_size"]
    n_tokens = side // 2 ** (mc["stages"] + 1)  # stem stride 4, then x2 per stage after the first
    n_obj = len(TARGET_CATEGORIES) + len(UNCOMMON_CATEGORIES)
    tr = parts.get("train", {})
    lines = [
        "## Perceptual Alignment Filter (goal-conditioned)",
        "",
        f"A_t = PAF(O_t, I_SD, I_inpaint, goal text), weights format `vista_mani.paf/{fmt}` "
        f"(`{card['weights']}`, {card['weights_bytes'] / 1e6:.2f} MB fp16, "
        f"{card['parameters']:,} parameters; an older /1 file is refused with a message to "
        f"retrain). ResNet-18 (torchvision layout, first {mc['stages']} stages) shared by O_t, "
        f"I_SD and I_inpaint at {side}x{side}; {mc['heads']}-head attention in which the "
        f"observation's {n_tokens}x{n_tokens} tokens query the imagined images' tokens plus one "
        "**goal token**; **FiLM** (scale, shift) from the goal vector on the fused tokens; a "
        f"decoder with skips from the observation's stages to A_t at {mc['out_size']}x"
        f"{mc['out_size']}. The goal vector is a small text encoder: mean of {mc['word_dim']}-d "
        "word embeddings over a fixed vocabulary that ships inside the weights file "
        f"({card['vocabulary_size']} words: the {n_obj} object classes' goal words, articles, the "
        "colour and size words of the semantic data's vocabulary; anything else -> UNK), then a "
        f"linear map to {mc['embed']}-d. `goal=None` uses a learned no-text vector. The agent "
        "encodes the goal once per episode (`paf.encode_goal(text)`) and the imagined inputs once "
        "per imagination (`paf.encode_imagined`); one per-step call `paf(obs, goal=g, "
        "return_embeddings=True, imagined_features=f)` takes "
        f"**{card['forward_ms_1_thread']} ms on 1 torch thread** (median, batch 1).",
        "",
    ]
    frames = f"; {frame_size}x{frame_size} with per-pixel classes" if frame_size else ""
    data = (
        f"Data (`vista_mani/offline/paf_goal_data.py`, cached under `{tc['work']}/`): the "
        f"localizer-v2 frames of `{d['dir']}` (exploration walks, approaches, random poses"
        f"{frames}), every {tc['holdout_every']}th train apartment held out as in `vista-mani "
        f"train semantic`. One sample = a frame + a goal: one of the {n_obj} object classes "
        f"({len(TARGET_CATEGORIES)} ObjectNav + {len(UNCOMMON_CATEGORIES)} uncommon) present in "
        "the frame (target = its mask) or a class absent from it (empty target; the sampling "
        "probabilities and the minimum goal size are `GoalDataConfig`'s). Goal text as "
        'the agent gets it (`goal_text`: "alarm clock", "garbage can", "traffic cone"). Imagined '
        f"inputs made as the agent makes them: the shipped `{im.get('backend')}` imaginer "
        f"(`{im.get('weights')}`) with {im.get('steps')} DDIM steps; caption = "
        '`TemplateCaptioner.static(goal, category)` or a dynamic-mode caption "a bedroom with a '
        'dresser and an alarm clock" (a random furniture noun of the caption priors and its '
        f"room; {tr.get('dynamic_captions', 0):,} of the {tr.get('samples', 0):,} train samples); "
        "I_SD = `imagine(caption, caption_seed(caption) ^ 0)`, I_inpaint = "
        f"`inpaint(view_{side}, inpaint_mask(({side}, {side})), caption, caption_seed(caption) "
        "+ 1)`. "
    )
    data += ", ".join(_part_text(k, p) for k, p in parts.items()) + "."
    inp = [p for p in parts.values() if p.get("inpaintings")]
    if inp:
        spi = [p["seconds_per_inpaint"] for p in inp]
        data += (
            f" Inpainting took {min(spi):.2f}-{max(spi):.2f} s per image on "
            f"{_threads(tc['threads'])}: "
            + ", ".join(_inpaint_text(k, p) for k, p in parts.items() if p.get("inpaintings"))
            + "."
        )
    lines += [data, ""]
    src = INIT_SOURCES.get(str(init.get("sha256")))
    start = "initialised from scratch"
    if init.get("tensors"):
        what = f" ({src[1]})" if src else ""
        start = (
            f"initialised from `{init['file']}`{what} where shapes match ({init['tensors']} "
            "tensors; the text parts start from scratch, FiLM from the identity)"
        )
    lines += [
        f"Training (`vista-mani train paf`): {start}, Adam {_sci(tc['lr'])} (text parts "
        f"{_n(tc['text_lr_mult'])}x) with {tc['warmup']} warm-up steps and a cosine over "
        f"{tc['steps']} steps, batch {tc['batch']}, BCE + soft Dice (weight "
        f"{_n(tc['dice_weight'])}), horizontal flips; imagined inputs blanked with p = "
        f"{_n(tc['blank_prob'])} and the text with p = {_n(tc['text_blank_prob'])}, so one "
        f"network serves all four variants below; with p = {_n(tc['text_aug_prob'])} the goal "
        'text is dressed as a description ("the small mug", now and then an unknown word). The '
        f"shipped step (best {card['best_step']} of {card['steps']}, {card['stop']}) and the "
        f"pixel threshold ({card['threshold']}) were chosen on the held-out train apartments' "
        f"pixel F1; {card['train_minutes']:.1f} min on {_threads(tc['threads'])}. Val was only "
        "measured.",
        "",
        "IoU and F1 are means over samples with the goal in view; pixel F1 pools all samples; a "
        f"false alarm is an absent-goal sample with >= {DETECTION_PIXELS} pixels of the "
        f"{mc['out_size']}x{mc['out_size']} map above the threshold.",
        "",
    ]
    ms = card.get("measurements") or {}
    titles = {
        "holdout_train": "**held-out TRAIN apartments**",
        "val": "**VAL apartments (measurement only)**",
    }
    for key, title in titles.items():
        m = ms.get(key)
        if m:
            lines += _variant_table(title, m)
    lines += _swap_table(ms)
    lines += _findings(ms, im.get("size"))
    if measured_with_other_filter(res, card):
        f = res["filter"]
        val = ms.get("val", {}).get("full", {})
        absent = val.get("n_negative", 0) / max(
            1, val.get("n_negative", 0) + val.get("n_positive", 0)
        )
        lines += [
            "The filter that `imagination_measurements.json` measured (threshold "
            f"{f['threshold']}, not the shipped one; val IoU {format_number(f['full']['iou'], 3)} "
            f"with the imagined inputs, {format_number(f['observation_only']['iou'], 3)} without, "
            f"on {f['full']['n_positive']} imagination-data val views with the goal in view) is not "
            "comparable sample by sample: those views were taken looking at the goal, these are "
            f"the agent's own frames, {format_percent(absent, 0)} % of the val samples with an "
            "absent goal.",
            "",
        ]
    if res:
        lines += ["![contact sheet](imagination_contact_sheet.png)", ""]
    return lines


def _part_text(key: str, p: dict) -> str:
    name = {"train": "train", "holdout": "held-out train", "val": "val"}.get(key, key)
    return (
        f"{p['samples']:,} {name} samples ({p['frames']:,} frames, {p['apartments']} apartments, "
        f"{p['positives']:,} with the goal in view)"
    )


def _inpaint_text(key: str, p: dict) -> str:
    name = {"train": "train", "holdout": "held-out train", "val": "val"}.get(key, key)
    n, extra = p["inpaintings"], p["inpaintings"] - p["samples"]
    why = f" ({p['samples']:,} samples + {extra:,} swap inputs)" if extra > 0 else ""
    return f"{n:,} {name} ones{why} in {p['inpaint_seconds'] / 60:.1f} min"


def _variant_table(title: str, m: dict) -> list[str]:
    fu = m["full"]
    lines = [
        f"{title} (n = {fu['n_positive']} samples with the goal in view, {fu['n_negative']} "
        f"with an absent goal; threshold {fu['threshold']}):",
        "",
        *table_header(["variant", "IoU", "F1", "pixel F1", "absent-goal false alarms %"]),
    ]
    lines += [_alignment_row(label, m[k]) for k, label in VARIANTS if k in m]
    return lines + [""]


def _swap_table(ms: dict) -> list[str]:
    rows = [
        table_row(
            [
                split,
                label,
                s["n"],
                f"{format_percent(s['changed_share'])} (pooled "
                f"{format_percent(s['changed_share_pooled'])})",
                f"{format_number(s['iou_before'], 3)} -> {format_number(s['iou_after'], 3)}",
                format_percent(s["swap_fires"]),
            ]
        )
        for key, split in SPLITS
        for kind, label in SWAPS
        if (s := ((ms.get(key) or {}).get("swap") or {}).get(kind))
    ]
    if not rows:
        return []
    return [
        "**Swap test** (same frame with the goal in view; the imagination and/or text of another "
        "object class that is absent from the frame):",
        "",
        *table_header(
            [
                "split",
                "swapped",
                "n",
                "A_t pixels that change %",
                "IoU with the true goal before -> after",
                f"swapped maps with >= {DETECTION_PIXELS} px %",
            ]
        ),
        *rows,
        "",
        "\"A_t pixels that change\" = |P xor P'| / |P or P'| per sample (P, P' = pixels above the "
        "threshold before and after the swap), mean over samples (pooled over all pixels in "
        "brackets).",
        "",
    ]


def _kind(diffs: list[float]) -> str:
    """'clear gain', 'clear loss', 'negligible' or 'small' for one difference per split."""
    if all(x >= CLEAR for x in diffs):
        return "clear gain"
    if all(x <= -CLEAR for x in diffs):
        return "clear loss"
    if all(abs(x) < NEGLIGIBLE for x in diffs):
        return "negligible"
    return "small"


def _trend(before: list[float], after: list[float], up: str, down: str) -> str:
    if all(a > b for b, a in zip(before, after, strict=True)):
        return up
    if all(a < b for b, a in zip(before, after, strict=True)):
        return down
    return "change"


def _change(x: float) -> str:
    return "< 0.001" if abs(x) < 0.0005 else f"{x:+.3f}"


def _findings(ms: dict, imagined_side: int | None) -> list[str]:
    """'What this says': one bullet each on the text, the imagined inputs and absent goals, whose
    wording follows from the card's numbers by the NEGLIGIBLE / CLEAR / FIRES rules."""
    splits = [(name, ms[key]) for key, name in SPLITS if ms.get(key)]
    if not splits or not all(k in m for _, m in splits for k, _ in VARIANTS):
        return []
    names = " / ".join(n for n, _ in splits)
    ms_ = [m for _, m in splits]
    swaps = [m.get("swap", {}) for m in ms_]

    def each(fn) -> str:
        """One value per split, 'a / b'."""
        return " / ".join(format_number(fn(m), 3) for m in ms_)

    # the text: full vs the same network with the text blanked
    d_text = [m["full"]["pixel_f1"] - m["no_text"]["pixel_f1"] for m in ms_]
    head = {
        "clear gain": "**The text carries the goal.**",
        "clear loss": "**The text hurts.**",
        "negligible": "**The text adds almost nothing.**",
        "small": "**The text helps a little.**",
    }[_kind(d_text)]
    pf = _trend(
        [m["no_text"]["pixel_f1"] for m in ms_],
        [m["full"]["pixel_f1"] for m in ms_],
        "rises",
        "falls",
    )
    fa = _trend(
        [m["no_text"]["false_alarm_rate"] for m in ms_],
        [m["full"]["false_alarm_rate"] for m in ms_],
        "rise",
        "fall",
    )
    text = (
        f"{head} With the text, pixel F1 {pf} from {each(lambda m: m['no_text']['pixel_f1'])} to "
        f"{each(lambda m: m['full']['pixel_f1'])} ({names}), and absent-goal false alarms {fa} ("
        + ", ".join(
            f"{format_percent(m['no_text']['false_alarm_rate'], 0)} -> "
            f"{format_percent(m['full']['false_alarm_rate'], 0)} %"
            for m in ms_
        )
        + ")."
    )
    if all("text" in s for s in swaps):
        st = [s["text"] for s in swaps]
        lowers = all(s["iou_after"] < s["iou_before"] for s in st)
        verb = "lowers" if lowers else "does not consistently lower"
        text += (
            " Swapping the text for another goal moves "
            + " / ".join(f"{format_percent(s['changed_share'])} %" for s in st)
            + f" of the marked pixels and {verb} IoU with the true goal ("
            + ", ".join(
                f"{format_number(s['iou_before'], 3)} -> {format_number(s['iou_after'], 3)}"
                for s in st
            )
            + ")."
        )
    bullets = [text]
    # the imagined inputs: with the text given (what the agent runs) and without it
    d_with = [m["full"]["iou"] - m["no_imagination"]["iou"] for m in ms_]
    d_without = [m["no_text"]["iou"] - m["neither"]["iou"] for m in ms_]
    si = [s["imagination"] for s in swaps if "imagination" in s]
    d_swap = [s["iou_after"] - s["iou_before"] for s in si]
    kind = _kind(d_with)
    if kind == "negligible" and all(abs(x) < NEGLIGIBLE for x in d_swap):
        head = "**The imagined inputs carry almost nothing.**"
    else:
        head = {
            "clear gain": "**The imagined inputs help.**",
            "clear loss": "**The imagined inputs hurt.**",
            "negligible": "**The imagined inputs add almost nothing to IoU.**",
            "small": "**The imagined inputs change little.**",
        }[kind]
    text = (
        f"{head} With the text given, blanking them changes IoU by "
        + " / ".join(_change(-x) for x in d_with)
        + f" ({names}); without the text they add "
        + " / ".join(_change(x) for x in d_without)
        + " IoU"
    )
    if si:
        text += (
            "; swapping only the imagination moves "
            + " / ".join(f"{format_percent(s['changed_share'])} %" for s in si)
            + " of the marked pixels and changes IoU with the true goal by "
            + " / ".join(_change(x) for x in d_swap)
        )
    text += "."
    if head.endswith("carry almost nothing.**") and imagined_side:
        text += (
            f" A {imagined_side}x{imagined_side} imagination plus an inpainting of the view "
            "centre tells the filter little the observation does not"
            + (
                "; the goal's identity comes from the text."
                if _kind(d_text) == "clear gain"
                else "."
            )
        )
    bullets.append(text)
    # absent goals
    far = [m["full"]["false_alarm_rate"] for m in ms_]
    fires = [s[k]["swap_fires"] for s in swaps for k, _ in SWAPS if k in s]
    rates = " / ".join(format_percent(x, 0 if max(far) >= FIRES else 1) for x in far)
    if max(far) >= FIRES:
        text = f"**It still fires on absent goals** in {rates} % ({names}) of frames"
    else:
        text = f"**It rarely fires on absent goals**: {rates} % ({names}) of frames"
    if fires:
        text += (
            f", and after a swap to an absent goal {format_percent(min(fires), 0)}-"
            f"{format_percent(max(fires), 0)} % of maps keep >= {DETECTION_PIXELS} pixels"
        )
    if fires and min(fires) >= 0.5 and max(far) >= FIRES:
        text += (
            ': the filter marks "objects like the goal" more than "this goal". The agent should '
            "treat A_t as a soft prior, not a detector."
        )
    else:
        text += "."
    bullets.append(text)
    return [
        "What this says (the card has no confidence intervals: below, a difference under "
        f"{NEGLIGIBLE} counts as negligible and one of {CLEAR} or more on every split as clear; "
        "rules fixed in `vista_mani/eval/pages/models_paf.py`):",
        "",
        *[f"- {b}" for b in bullets],
        "",
    ]


def _alignment_row(variant: str, m: dict) -> str:
    return table_row(
        [variant]
        + [format_number(m[k], 3) for k in ("iou", "f1", "pixel_f1")]
        + [format_percent(m["false_alarm_rate"])]
    )


# ----------------------------------------------------------------------------- format 1
def _v1_section(card: dict, res: dict) -> list[str]:
    """The /1 filter (no text): its card, and the val block of ``imagination_measurements.json``."""
    mc, ho = card["model_config"], card["holdout_train"]
    lines = [
        "## Perceptual Alignment Filter",
        "",
        f"ResNet-18 (torchvision layout, random init; first {mc['stages']} stages) shared by O_t, "
        f"I_SD and I_inpaint at {mc['image_size']}x{mc['image_size']}; {mc['heads']}-head "
        f"attention (observation tokens query the imagined images' tokens, width {mc['embed']}); "
        f"a decoder with skips from the observation's stages to A_t at "
        f"{mc['out_size']}x{mc['out_size']}. BCE + soft Dice, Adam "
        f"{card['train_config']['lr']}, imagined inputs blanked with probability "
        f"{card['train_config']['blank_prob']} in training, early stopping on the held-out train "
        f"apartments' pixel F1; threshold {card['threshold']} tuned there. I_SD / I_inpaint for "
        f"training came from `{card.get('imagination', {}).get('backend')}`.",
        "",
        f"Held-out TRAIN apartments: IoU {format_number(ho['full']['iou'], 3)} (observation only "
        f"{format_number(ho['observation_only']['iou'], 3)}).",
        "",
    ]
    if not (res and "filter" in res):
        return lines
    fu, ob = res["filter"]["full"], res["filter"]["observation_only"]
    lines += [
        "### Alignment on val observations",
        "",
        *table_header(["variant", "IoU", "F1", "pixel F1", "false alarms on goal-free views %"]),
        _alignment_row("full filter (O_t, I_SD, I_inpaint)", fu),
        _alignment_row("observation only (imagined inputs blanked)", ob),
        "",
        f"n = {fu['n_positive']} val observations with the goal in view, {fu['n_negative']} "
        f"without; threshold {res['filter']['threshold']}.",
        "",
    ]
    gain = fu["iou"] - ob["iou"]
    lo, hi = res["filter"]["iou_gain_ci95"]
    ci = f"{gain:+.4f} IoU, 95 % paired-bootstrap interval {format_interval(lo, hi, 4)}"
    if lo > 0:
        verdict = (
            f"Here imagination helps alignment, a little: {ci} over the observation-only variant "
            "(the same network with the imagined inputs blanked)."
        )
    elif hi < 0:
        verdict = f"Here imagination hurts alignment: {ci}."
    else:
        verdict = (
            f"Here imagination does not measurably help alignment ({ci}). Without the imagined "
            "inputs the filter has no information about the goal, so it marks whatever "
            "goal-like object is salient; the imagined images carry the goal only as far as the "
            "small imaginer renders it recognisably (see the scores above)."
        )
    return lines + [verdict, "", "![contact sheet](imagination_contact_sheet.png)", ""]


# ----------------------------------------------------------------------------- int8
def int8_section(card: dict) -> list[str]:
    """The int8 filter's paragraph, from ``paf_int8.json`` (empty without the card)."""
    if not card:
        return []
    cal, fid = card["calibration"], card["fidelity_heldout_train"]
    sp = card["speed_one_thread"]
    return [
        "### int8 inference (`filter_precision=int8`, the default)",
        "",
        f"`{card['weights']}` ({card['weights_bytes'] / 1e6:.2f} MB) holds the filter's encoder, "
        "decoder blocks and head as int8 convolutions (PyTorch FX static quantization, fbgemm, "
        "per-channel weights, histogram-calibrated activations); the token projection, attention, "
        "LayerNorm, FiLM and text encoder stay fp32. It is tied to the fp32 file by its SHA-256 "
        f"(`{card['fp32_sha256'][:12]}...`). Calibrated on {cal['frames']} exploration-walk frames "
        f"of {len(cal['apartments'])} train apartments outside the held-out ones "
        f"({cal['dynamic_frames']} with a dynamic-mode caption; imaginations: "
        f"{cal['imagination']}) by `python -m vista_mani.offline.paf_quantize`.",
        "",
        f"Fidelity to fp32 on {fid['frames']} frames of the held-out TRAIN apartments: mean "
        f"|p_int8 - p_fp32| = {fid['mean_abs_prob_diff']:.4f}; IoU of the two masks at the "
        f"threshold {fid['mask_iou_mean']:.3f} (lowest {fid['mask_iou_min']:.3f}, over the "
        f"{fid['frames_with_a_mask']} frames where either marks a pixel); "
        f"{fid['empty_vs_nonempty_frames']} frames where one mask is empty and the other not; "
        f"|s_t difference| {fid['similarity_abs_diff_mean']:.4f} on average "
        f"(max {fid['similarity_abs_diff_max']:.4f}). One per-step call on 1 torch thread (median "
        f"of 50, measured twice): {_twice(sp, 'fp32_ms')} ms fp32, {_twice(sp, 'int8_ms')} ms "
        "int8. "
        "`filter_precision=fp32` runs the trained fp32 filter.",
        "",
    ]


def _twice(speed: dict, key: str) -> str:
    again = speed.get(f"{key}_again")
    return f"{speed[key]:.1f}" + (f" / {again:.1f}" if again is not None else "")
