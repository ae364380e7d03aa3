"""docs/models.md as ``vista-mani results imagination --report-only`` writes it from the shipped cards:
the goal-conditioned filter's section carries the card's numbers, no /1 alignment block, and the
findings follow the numbers."""

from __future__ import annotations

import copy
import json

import numpy as np

from vista_mani.eval.pages import models_paf as MP
from vista_mani.eval.pages.models import resume_chunks, semantic_replay_commands, write_models_md
from vista_mani.paths import model_file


def _json(name: str) -> dict:
    return json.loads(model_file(name).read_text())


def _row(text: str, label: str) -> list[str]:
    """The cells of the first table row whose first cell is ``label``."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("|") and cells[0] == label:
            return cells
    raise AssertionError(f"no table row {label!r}")


def test_shipped_page_has_the_paf2_numbers_and_no_v1_block(tmp_path):
    card, res = _json("paf.json"), _json("imagination_measurements.json")
    assert card["format"] == 2 and "filter" in res  # the /1 block would have data to print
    text = write_models_md(tmp_path / "models.md", res)
    section = text.split("## Perceptual Alignment Filter (goal-conditioned)")[1].split("\n## ")[0]
    held, val = section.split("**VAL apartments (measurement only)**")
    for part, key in ((held, "holdout_train"), (val, "val")):
        full = card["measurements"][key]["full"]
        assert _row(part, "full (O_t, I_SD, I_inpaint, text)")[1:4] == [
            f"{full[k]:.3f}" for k in ("iou", "f1", "pixel_f1")
        ]
    no_text = card["measurements"]["holdout_train"]["no_text"]
    assert (
        _row(held, "text blanked (O_t + imaginations)")[4]
        == f"{100 * no_text['false_alarm_rate']:.1f}"
    )
    sw = card["measurements"]["val"]["swap"]["text"]
    assert [r for r in section.splitlines() if r.startswith("| val | text only")] == [
        f"| val | text only (imagination fixed) | {sw['n']} | {100 * sw['changed_share']:.1f} "
        f"(pooled {100 * sw['changed_share_pooled']:.1f}) | {sw['iou_before']:.3f} -> "
        f"{sw['iou_after']:.3f} | {100 * sw['swap_fires']:.1f} |"
    ]
    assert f"**{card['forward_ms_1_thread']} ms on 1 torch thread**" in section
    assert "### Alignment on val observations" not in text
    assert "false alarms on goal-free views" not in text
    top = _row(text, MP.paf_label(card))
    assert (
        top[4]
        == f"semantic data {card['data']['manifest_hash']}, goal data {card['data']['goal_data_key']}"
    )
    assert card["reproduce"] in text and "git show 6d3b6bc:vista_mani/data/models/paf.pt" in text


def test_findings_follow_the_numbers():
    card = _json("paf.json")
    text = "\n".join(MP.paf_section(card, {}, None))
    assert "**The text carries the goal.**" in text
    assert "**The imagined inputs carry almost nothing.**" in text
    changed = copy.deepcopy(card)
    for key in ("holdout_train", "val"):
        m = changed["measurements"][key]
        m["no_imagination"]["iou"] = m["full"]["iou"] - 0.05
        m["no_text"]["pixel_f1"] = m["full"]["pixel_f1"] + 0.001
        m["full"]["false_alarm_rate"] = 0.02
    text = "\n".join(MP.paf_section(changed, {}, None))
    assert "**The imagined inputs help.**" in text and "carry almost nothing" not in text
    assert "**The text adds almost nothing.**" in text and "carries the goal" not in text
    assert "**It rarely fires on absent goals**" in text and "soft prior" not in text


def test_detection_pixels_match_the_trainer():
    from vista_mani.offline.paf_train import mask_metrics

    true = np.zeros((2, 8, 8), bool)
    prob = np.zeros((2, 8, 8), np.float32)
    prob[0].flat[: MP.DETECTION_PIXELS - 1] = 1.0
    prob[1].flat[: MP.DETECTION_PIXELS] = 1.0
    assert mask_metrics(prob, true, 0.5)["false_alarm_rate"] == 0.5


def test_semantic_replay_chunks_from_the_card():
    card = _json("localizer_semantic.json")
    card.pop("reproduce", None)
    chunks = resume_chunks(card)
    assert chunks[-1] == card["train_config"]["steps"] == card["steps"]
    assert all(c in {h["step"] for h in card["history"]} for c in chunks)
    cmds = semantic_replay_commands(card)
    assert len(cmds) == len(chunks) and "--resume" not in cmds[0]
    assert all(f"--resume --steps {c} " in cmd for c, cmd in zip(chunks[1:], cmds[1:], strict=True))
    one_go = {**card, "history": [h for h in card["history"] if h["step"] <= chunks[0]]}
    assert resume_chunks(one_go) == [card["train_config"]["steps"]]


def test_replay_table_lists_a_replay_of_the_current_chain_only(tmp_path, monkeypatch):
    from vista_mani.eval.pages import models as M

    card = _json("localizer_semantic.json")
    chain = " && ".join(semantic_replay_commands(card))
    entry = {"tensors": 86, "tensors_equal": 86, "max_abs_diff": 0.0, "minutes": 200.0}
    entry.update(date="2026-12-17", shipped="localizer_semantic.pt", thresholds_equal=True)
    (tmp_path / "reproductions.json").write_text(
        json.dumps({"localizer v2": {**entry, "command": chain}})
    )
    monkeypatch.setattr(M, "model_file", lambda name: tmp_path / name)
    lines = M._reproductions({"localizer v2": (card, chain)})
    row = next(ln for ln in lines if ln.startswith("| localizer v2"))
    assert "86 / 86, thresholds equal" in row and "200.0 min" in row
    assert not any(ln.startswith("No replay") for ln in lines)
    # a replay of another command is of an earlier version: named, not tabled
    old = {**entry, "command": "vista-mani train semantic --steps 3000"}
    (tmp_path / "reproductions.json").write_text(json.dumps({"localizer v2": old}))
    lines = M._reproductions({"localizer v2": (card, chain)})
    assert not any(ln.startswith("| localizer v2") for ln in lines)
    assert any("is of an earlier version" in ln for ln in lines)
