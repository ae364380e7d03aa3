"""The crop verifier (VISTA stage 2's close look): crops, both backends, the reasoner's verdict and
its effect on the agent's Stop."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vista_mani.agents.vista.models import crop_verifier as cv
from vista_mani.agents.vista.reasoning.base import Candidate
from vista_mani.agents.vista.reasoning.rules import RulesReasoner

CATS = ("Apple", "Bowl", "Mug")


def _mask(shape=(64, 64)):
    m = np.zeros(shape, bool)
    m[10:20, 30:50] = True  # 200 px, the largest
    m[40:44, 5:9] = True  # 16 px
    m[60:62, 60:62] = True  # 4 px: below min_pixels
    return m


def test_components_are_largest_first_and_drop_small_ones():
    comps = cv.components(_mask(), 8)
    assert [int(c.sum()) for _, c in comps] == [200, 16]
    assert comps[0][0] == (slice(10, 20), slice(30, 50))


def test_crop_is_square_around_the_component_with_its_mask():
    rgb = np.zeros((64, 64, 3), np.uint8)
    rgb[10:20, 30:50] = (200, 10, 10)
    sl, comp = cv.components(_mask(), 8)[0]
    x = cv.crop(rgb, sl, comp, cv.CropConfig(size=24))
    assert x.shape == (24, 24, 4) and x.dtype == np.uint8
    # the component is centred and covered by the mask channel; the small one is not in it
    assert x[12, 12, 3] == 255 and x[12, 12, 0] == 200 and x[0, 0, 3] == 0
    assert 0.1 < (x[..., 3] > 127).mean() < 0.3  # 200 px of a 35 x 40 square (clipped at the top)


@pytest.fixture(scope="module")
def tiny_learned(tmp_path_factory):
    torch.manual_seed(0)
    net = cv.CropVerifierNet(cv.NetConfig(channels=(4, 8), classes=CATS))
    path = tmp_path_factory.mktemp("verifier") / "v.pt"
    cv.save_weights(net, cv.CropConfig(size=16), path, {"note": "test"})
    return path


def test_learned_verifier_loads_scores_and_names_its_errors(tiny_learned, tmp_path):
    v = cv.make_verifier("learned", str(tiny_learned))
    assert v.crop_config.size == 16 and v.knows("Bowl") and not v.knows("Laptop")
    rgb = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    p = v.score(rgb, _mask(), "Bowl")
    assert 0.0 <= p <= 1.0
    assert p == v.score(rgb, _mask(), "Bowl")  # deterministic
    # the class changes the answer (the embedding is an input)
    assert p != v.score(rgb, _mask(), "Apple")
    assert v.score(rgb, np.zeros((64, 64), bool), "Bowl") is None  # nothing detected
    assert v.score(rgb, _mask(), "Laptop") is None  # a category it does not know
    with pytest.raises(cv.VerifierError, match="does not exist"):
        cv.make_verifier("learned", str(tmp_path / "missing.pt"))
    bad = tmp_path / "bad.pt"
    torch.save({"format": "other"}, bad)
    with pytest.raises(cv.VerifierError, match="bad.pt"):
        cv.make_verifier("learned", str(bad))
    with pytest.raises(cv.VerifierError, match="unknown verifier"):
        cv.make_verifier("owl")


def test_clip_verifier_runs_on_a_tiny_local_checkpoint(tmp_path):
    from tiny_clip import save_tiny_clip

    save_tiny_clip(tmp_path)
    v = cv.make_verifier("clip", str(tmp_path))
    assert v.crop_config.size == 32
    rgb = np.random.default_rng(1).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    p = v.score(rgb, _mask(), "Mug")
    assert 0.0 < p < 1.0 and p == v.score(rgb, _mask(), "Mug")
    assert p != v.score(rgb, _mask(), "AlarmClock")


def _stop(verifier: float, attempts: int = 0, agreement: float = 1.0) -> Candidate:
    cues = (("agreement", agreement), ("memory", 0.9), ("attempts", float(attempts)))
    return Candidate("STOP", "stop", (*cues, ("verifier", verifier)), kind="stop")


def test_the_verifier_decides_the_stop_verdict_over_the_filter():
    r = RulesReasoner(verifier_accept=0.5, verifier_reject=0.3, closer_limit=2)
    assert r.verdict(_stop(0.9, agreement=0.0)) == "accept"
    # a doubting verifier asks for another look although the filter and memory agree fully
    assert r.verdict(_stop(0.2)) == "closer"
    assert r.verdict(_stop(0.2, attempts=2)) == "reject"
    assert r.verdict(_stop(0.4, attempts=2)) == "accept"
    # without a verifier answer (-1) the filter rule of before applies
    assert r.verdict(_stop(-1.0)) == "accept"
    assert r.verdict(_stop(-1.0, agreement=0.0)) == "accept"  # memory 0.9 >= memory_accept


class _FixedVerifier(cv.Verifier):
    def __init__(self, p: float):
        self.p = p

    def knows(self, category: str) -> bool:
        return True

    def score_crops(self, crops, category):
        return np.full(len(crops), self.p)


class _RedVerifier(_FixedVerifier):
    """p(goal) = the red share of the crop's masked pixels: tells the two components apart."""

    def score_crops(self, crops, category):
        m = crops[..., 3] > 127
        return np.array(
            [float((c[..., 0][mm] > 127).mean()) for c, mm in zip(crops, m, strict=True)]
        )


def test_the_verifier_scores_the_component_of_the_instance_not_the_largest():
    rgb = np.zeros((64, 64, 3), np.uint8)
    rgb[10:20, 30:50] = (200, 10, 10)  # the largest component: red
    rgb[40:44, 5:9] = (10, 10, 200)  # the small one: blue
    v = _RedVerifier(0.0)
    assert v.score(rgb, _mask(), "Mug") == 1.0  # no instance pixels given: the largest
    small = np.argwhere(_mask()[36:48, 0:12]) + (36, 0)  # the instance's pixels: the small one
    assert v.score(rgb, _mask(), "Mug", small) == 0.0
    assert v.score(rgb, _mask(), "Mug", np.array([[61, 61]])) == 1.0  # in no component: largest
    assert v.score(rgb, _mask(), "Mug", np.zeros((0, 2), np.int64)) == 1.0


def test_a_doubting_verifier_keeps_the_agent_from_stopping(box_world, run_episode, vista_models):
    pytest.importorskip("diffusers")
    from test_vista_agent import _FixedFilter

    from vista_mani.agents.vista.agent import VistaPolicy
    from vista_mani.envs.actions import STOP as STOP_ACTION

    torch.manual_seed(0)
    runs = {}
    for p_goal, last_resort in ((0.9, False), (0.05, False), (0.05, True)):
        pol = VistaPolicy(**vista_models, verifier="none", last_resort=last_resort)
        pol.verifier = _FixedVerifier(p_goal)
        pol.localizer.text.relevance = lambda obs: obs["test_mask"].astype(np.float32)
        pol.alignment.paf = _FixedFilter(1.0)  # the filter agrees fully: only the verifier doubts
        world = box_world.BoxWorld(
            room=(-1.0, -1.5, 3.0, 1.5), boxes=((1.6, -0.2, 0.0, 1.9, 0.2, 0.6),), target=0
        )
        actions, _, _ = run_episode(pol, world, max_steps=120)
        stops = [d for r in pol.episode_trace() for d in r["decisions"] if d["decision"] == "stop"]
        runs[p_goal, last_resort] = (actions, [d["choice"] for d in stops], stops)
    sure, doubt, late = runs[0.9, False], runs[0.05, False], runs[0.05, True]
    assert sure[0][-1] == STOP_ACTION and sure[2][-1]["verdicts"]["STOP"] == "accept"
    assert [d["verdicts"]["STOP"] for d in doubt[2][:3]] == ["closer", "closer", "reject"]
    assert STOP_ACTION not in doubt[0]  # the rejected goal was never stopped at
    # with the last resort the same doubt ends in a Stop there, once the budget is nearly spent
    assert late[0][: len(late[0]) - 40] == doubt[0][: len(late[0]) - 40]
    assert late[0][-1] == STOP_ACTION and late[1][-1].endswith("STOP (last resort)")
    assert 120 - 40 < len(late[0]) <= 120


def test_verifier_data_labels_each_category_component_from_the_ground_truth():
    from vista_mani.offline.verifier_data import episode_ids, frame_samples

    rgb = np.zeros((64, 64, 3), np.uint8)
    cal = np.zeros((2, 64, 64), np.float32)
    cal[0, 5:15, 5:15] = 0.9  # "Bowl" fires on a bowl: true
    cal[1, 40:50, 40:50] = 0.9  # "Mug" fires on the table: false
    cal[1, 5:15, 20:30] = 0.9  # "Mug" half on a mug: 20 % of its pixels, ambiguous, left out
    seg = np.full((64, 64), "_", dtype=object)
    seg[5:15, 5:15] = "Bowl"
    seg[5:7, 20:30] = "Mug"
    xs, ys, cs, ns = frame_samples(rgb, cal, seg, ("Bowl", "Mug"), cv.CropConfig(size=16))
    assert ys == [True, False] and cs == [0, 1] and ns == [100, 100]
    assert all(x.shape == (16, 16, 4) for x in xs)
    train, held = episode_ids(False, 3, 2), episode_ids(True, 6, 3)
    assert len(train) == 162 and len(held) == 36
    assert {i[:9] for i in held} == {f"train_{k:03d}" for k in range(0, 60, 10)}
    assert not {i[:9] for i in train} & {i[:9] for i in held}


def test_verifier_trainer_writes_loadable_weights_and_a_card(tmp_path):
    import json

    from vista_mani.offline.verifier_train import TrainConfig, train

    rng = np.random.default_rng(0)
    for name in ("train", "held"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "manifest.json").write_text(json.dumps({"episodes": ["e"]}))
        n = 40
        np.savez_compressed(
            tmp_path / name / "chunk_000.npz",
            x=rng.integers(0, 255, (n, 48, 48, 4), dtype=np.uint8),
            y=np.arange(n) % 3 != 0,
            c=(np.arange(n) % 12).astype(np.int8),
            pixels=rng.integers(10, 200, n).astype(np.int32),
            episode=np.zeros(n, np.int32),
        )
    cfg = TrainConfig(
        data=str(tmp_path / "train"),
        heldout_data=str(tmp_path / "held"),
        out=str(tmp_path / "v.pt"),
        work=str(tmp_path / "work"),
        steps=4,
        batch=8,
        warmup=1,
        eval_every=2,
        time_limit_min=0,
    )
    card = train(cfg, progress=False)
    assert card["steps"] == 4 and len(card["history"]) == 2
    assert json.loads((tmp_path / "v.json").read_text())["weights_bytes"] > 0
    v = cv.make_verifier("learned", str(tmp_path / "v.pt"))
    assert (
        v.knows("Mug") and 0.0 <= v.score_crops(np.zeros((1, 48, 48, 4), np.uint8), "Mug")[0] <= 1
    )


def test_background_recolouring_keeps_the_object_and_changes_its_surroundings():
    from vista_mani.offline.verifier_train import recolour_background

    rng = np.random.default_rng(0)
    x = rng.integers(30, 220, (6, 16, 16, 4), dtype=np.uint8)
    x[..., 3] = 0
    x[:, 4:10, 4:10, 3] = 255  # the detection's mask
    assert recolour_background(x, rng, 0.0) is x  # off: no copy, no random draws
    y = recolour_background(x, np.random.default_rng(1), 1.0)
    obj = x[..., 3] > 0
    assert np.array_equal(y[obj], x[obj]) and np.array_equal(y[..., 3], x[..., 3])
    assert all((y[k][~obj[k]] != x[k][~obj[k]]).mean() > 0.5 for k in range(len(x)))
    assert np.array_equal(y, recolour_background(x, np.random.default_rng(1), 1.0))


def test_the_recolouring_choice_is_copied_into_the_card_and_rendered(tmp_path):
    import json

    from vista_mani.eval.pages.models import verifier_selection_commands
    from vista_mani.eval.pages.models_verifier import selection_lines
    from vista_mani.offline.verifier_train import selection_entry

    keep = {"0.2": {"true_kept": 0.9, "false_kept": 0.4}}
    check = {
        "train_config": {"recolour": 0.5},
        "metrics_heldout": {"auc_stop_like": 0.93},
        "metrics_unseen_styles": {
            "styles": ["coastal"],
            "auc_stop_like": 0.9,
            "auc_all": 0.89,
            "kept_at_threshold": keep,
        },
    }
    (tmp_path / "c.json").write_text(json.dumps(check))
    (tmp_path / "plain.json").write_text(json.dumps({"train_config": {}}))
    entry = selection_entry(str(tmp_path / "c.json"))
    assert entry["recolour"] == 0.5 and entry["auc_stop_like"] == 0.9
    with pytest.raises(ValueError, match="plain.json: not a cross-style"):
        selection_entry(str(tmp_path / "plain.json"))
    card = {"train_config": {"recolour": 0.5, "steps": 9, "threads": 1}}
    assert selection_lines(card) == [] and verifier_selection_commands(card) == []
    card["recolour_selection"] = [entry]
    assert any("| 0.5 | 0.900 | 90.0 | 40.0 | 0.930 |" in line for line in selection_lines(card))
    (cmd,) = verifier_selection_commands(card)
    assert "--recolour 0.5 --unseen-styles coastal" in cmd and "--steps 9" in cmd
    # the cross-style card gone (a clean checkout): the schedule the entry recorded, not the card's
    (tmp_path / "c.json").unlink()
    card["recolour_selection"] = [entry | {"train_config": {"steps": 7, "threads": 2}}]
    (cmd,) = verifier_selection_commands(card)
    assert "--steps 7 --threads 2" in cmd


def _chunk(folder, ids, n, seed):
    import json

    rng = np.random.default_rng(seed)
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps({"episodes": ids}))
    np.savez_compressed(
        folder / "chunk_000.npz",
        x=rng.integers(0, 255, (n, 8, 8, 4), dtype=np.uint8),
        y=np.arange(n) % 2 == 0,
        c=np.zeros(n, np.int8),
        pixels=np.full(n, 30, np.int32),
        episode=(np.arange(n) % len(ids)).astype(np.int32),
    )


def test_several_data_folders_concatenate_with_their_episode_ids_kept_apart(tmp_path):
    from vista_mani.offline.verifier_data import load_many

    _chunk(tmp_path / "a", ["train_001_Mug_00", "train_001_Vase_00"], 4, 0)
    _chunk(tmp_path / "b", ["train_002_Mug_00~repaint"], 3, 1)
    d, names = load_many([tmp_path / "a", tmp_path / "b"])
    assert len(d["y"]) == 7 and names[2] == "train_002_Mug_00~repaint"
    assert [names[e][:9] for e in d["episode"]] == ["train_001"] * 4 + ["train_002"] * 3
    one, _ = load_many(str(tmp_path / "a"))  # a single folder, as older cards name it
    assert np.array_equal(one["x"], d["x"][:4])
    with pytest.raises(FileNotFoundError, match="no chunk"):
        load_many([tmp_path / "a", tmp_path / "missing"])


def test_the_models_page_rebuilds_each_verifier_data_command_from_its_folder(tmp_path):
    from vista_mani.eval.pages.models import verifier_data_commands, verifier_replay_command

    _chunk(tmp_path / "rp", [f"train_{a:03d}_Mug_01~repaint" for a in (1, 2)] * 2, 4, 0)
    _chunk(tmp_path / "held", ["train_000_Mug_03", "train_010_Mug_03"], 2, 1)
    tc = {"data": [str(tmp_path / "rp")], "heldout_data": str(tmp_path / "held")}
    card = {"train_config": tc | {"steps": 9, "threads": 1, "recolour": 0.5}, "steps": 9}
    rp, held = verifier_data_commands(card)
    assert rp.endswith("--episode 1 --per-apartment 2 --repaint") and "--heldout" not in rp
    assert held.endswith("--heldout --episode 3 --per-apartment 1")
    assert f"--data {tmp_path / 'rp'} --heldout-data {tmp_path / 'held'}" in (
        verifier_replay_command(card)
    )


def test_the_data_command_travels_from_the_manifest_to_the_card_and_the_page(tmp_path):
    """A clean checkout has no data folders: the page prints the command the card recorded."""
    import argparse

    from vista_mani.eval.pages.models import verifier_data_commands
    from vista_mani.offline.verifier_data import data_command
    from vista_mani.offline.verifier_train import data_commands

    args = argparse.Namespace(
        out=str(tmp_path / "rp"),
        heldout=False,
        episode=4,
        per_apartment=2,
        repaint=True,
        reshape=False,
    )
    line = data_command(args)
    assert (
        line == f"vista-mani data verifier --out {args.out} --episode 4 --per-apartment 2 --repaint"
    )
    (tmp_path / "rp").mkdir()
    (tmp_path / "rp" / "manifest.json").write_text(json.dumps({"command": line}))
    recorded = data_commands((args.out, str(tmp_path / "gone")))
    assert recorded == {args.out: line}  # a folder without a manifest is left out
    tc = {"data": [args.out], "heldout_data": str(tmp_path / "gone")}
    card = {"train_config": tc, "data": {"commands": recorded}}
    (tmp_path / "rp" / "manifest.json").unlink()  # the page no longer needs the folder
    assert verifier_data_commands(card) == [
        line,
        f"vista-mani data verifier --out {tmp_path / 'gone'}  # (its manifest is not here)",
    ]


def test_a_reshaped_folder_is_rebuilt_with_its_flag(tmp_path):
    """Folders of reshaped apartments (ids ``...~reshape``) print ``--reshape``, whether the line
    comes from the data command or is rebuilt from the manifest's ids."""
    import argparse

    from vista_mani.eval.pages.models import verifier_data_commands
    from vista_mani.offline.verifier_data import data_command

    args = argparse.Namespace(
        out=str(tmp_path / "rs"),
        heldout=True,
        episode=3,
        per_apartment=1,
        repaint=False,
        reshape=True,
    )
    line = data_command(args)
    assert line.endswith("--heldout --episode 3 --per-apartment 1 --reshape")
    (tmp_path / "rs").mkdir()
    ids = [f"train_{i:03d}_Mug_03~reshape" for i in range(0, 60, 10)]
    (tmp_path / "rs" / "manifest.json").write_text(json.dumps({"episodes": ids}))
    tc = {"data": [], "heldout_data": args.out}
    assert verifier_data_commands({"train_config": tc}) == [line]
