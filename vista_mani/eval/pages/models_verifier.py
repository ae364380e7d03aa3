"""The crop verifier's part of ``docs/models.md``, rendered from its card ``crop_verifier.json``."""

from __future__ import annotations

from vista_mani.eval.pages.tables import format_number, table_header, table_row


def verifier_section(card: dict) -> list[str]:
    """What the verifier is, what it was trained on, and how it separates the localizer's true
    detections from its false alarms on held-out TRAIN apartments (the card's measurements)."""
    if not card:
        return []
    m, d = card.get("metrics_heldout", {}), card.get("data", {})
    n = m.get("n_stop_like", {})
    lines = [
        "## Crop verifier (`verifier=learned`, VISTA's stage 2)",
        "",
        "Why: on held-out train episodes most of VISTA's wrong-place stops were the localizer "
        "calling another target category the goal at 0.5-0.9 m, with the goal class the arg-max "
        "of nearly every detected pixel, and the filter's agreement was 0 at true stops as often "
        "as at false ones. The verifier looks at the detection's crop at the observation's full "
        "resolution (224 px, where the localizer sees 112): a square around the detected component "
        "that holds the pixels of the instance being stopped at (the largest one when none does), "
        "48x48 RGB plus the component's mask, and the goal category as an embedding; "
        f"{card.get('parameters', 0):,} parameters, fp16. Adaptation to a small CPU model: the "
        "seed's VLM verification becomes this classifier plus the rules of stage 2 (accept, look "
        "closer, reject).",
        "",
        f"Data (`vista-mani data verifier`): crops of every target category's detections along CoW's "
        f"trajectories, {d.get('train', {}).get('n', 0):,} from train apartments and "
        f"{d.get('heldout', {}).get('n', 0):,} from the held-out train apartments (measurement and "
        "checkpoint selection), labelled from the ground-truth segmentation (true: >= 30 % of the "
        "component on the category; false: < 5 %).",
        *parts_lines(d.get("parts") or []),
        "",
        f"Held-out train AUC, true detection vs false alarm: {format_number(m.get('auc_all'), 3)} "
        f"over all crops, {format_number(m.get('auc_stop_like'), 3)} over stop-like ones (>= "
        f"{card.get('train_config', {}).get('stop_pixels', '?')} pixels: {n.get('true', 0)} true, "
        f"{n.get('false', 0)} false), where the component's pixel count alone gives "
        f"{format_number(m.get('pixels_auc_stop_like'), 3)}.",
        "",
        *table_header(["p(goal) threshold", "true stop-like kept %", "false stop-like kept %"]),
    ]
    for t, k in sorted(m.get("kept_at_threshold", {}).items()):
        lines.append(
            table_row(
                [t, format_number(100 * k["true_kept"], 1), format_number(100 * k["false_kept"], 1)]
            )
        )
    return [*lines, "", *selection_lines(card)]


def selection_lines(card: dict) -> list[str]:
    """The cross-style runs that chose the background-recolouring share (card
    ``recolour_selection``), one table row each."""
    sel = card.get("recolour_selection") or []
    if not sel:
        return []
    styles = ", ".join(sel[0]["unseen_styles"])
    chosen = card.get("train_config", {}).get("recolour", 0.0)
    lines = [
        f"Background recolouring (shipped share {chosen}): val and test apartments keep the target "
        "categories' palettes but change every colour around them, so a share of the training crops "
        "get a random colour transform outside the detection. The share was chosen on train only: "
        f"verifiers trained without the apartments of the train styles {styles} and measured on "
        "theirs (the proxy for unseen palettes; `vista-mani train verifier --unseen-styles ... "
        "--recolour R`):",
        "",
        *table_header(
            [
                "recolour share",
                "unseen-style AUC (stop-like)",
                "true kept at 0.2 %",
                "false kept at 0.2 %",
                "held-out apartments AUC (stop-like)",
            ]
        ),
    ]
    for e in sorted(sel, key=lambda e: e["recolour"]):
        lines.append(
            table_row(
                [
                    str(e["recolour"]),
                    format_number(e["auc_stop_like"], 3),
                    format_number(100 * e["true_kept_0.2"], 1),
                    format_number(100 * e["false_kept_0.2"], 1),
                    format_number(e["heldout_auc_stop_like"], 3),
                ]
            )
        )
    return [*lines, ""]


def parts_lines(parts: list[dict]) -> list[str]:
    """One sentence on the training folders when there are several (plain, repainted,
    reshaped)."""
    if len(parts) < 2:
        return []
    rp = sum(p["n"] for p in parts if p.get("repaint"))
    rs = sum(p["n"] for p in parts if p.get("reshape"))
    said = []
    if rp:
        said.append(
            f"{rp:,} of them from the `repaint` variant of their apartments (the same layout and "
            "targets under colours no train style uses, the train-side proxy for val's unseen "
            "palettes)"
        )
    if rs:
        said.append(
            f"{rs:,} from the `reshape` variant (furniture shapes no style uses, the proxy for "
            "val's unseen shapes)"
        )
    return [
        f"The training crops come from {len(parts)} data folders ("
        + ", ".join(f"`{p['folder']}` {p['n']:,}" for p in parts)
        + ")"
        + ("; " + "; ".join(said) if said else "")
        + "."
    ]
