"""The crop verifier (VISTA stage 2's close look): crops, both backends, the reasoner's verdict and
its effect on the agent's Stop."""

from __future__ import annotations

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
    from test_clip_localizers import _VISION, _text_config, _tokenizer
    from transformers import CLIPConfig, CLIPModel

    tok, vocab = _tokenizer()
    cfg = CLIPConfig(
        text_config=_text_config(vocab, 77),
        vision_config=dict(_VISION, image_size=32),
        projection_dim=16,
    )
    torch.manual_seed(0)
    CLIPModel(cfg).save_pretrained(tmp_path)
    tok.save_pretrained(tmp_path)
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


def test_a_doubting_verifier_keeps_the_agent_from_stopping(box_world, run_episode, tmp_path):
    pytest.importorskip("diffusers")
    from test_vista_agent import _FixedFilter

    from vista_mani.agents.vista.agent import VistaPolicy
    from vista_mani.agents.vista.imagination import diffusion
    from vista_mani.agents.vista.models import paf
    from vista_mani.envs.actions import STOP as STOP_ACTION

    torch.manual_seed(0)
    dcfg = diffusion.DiffusionConfig(
        image_size=16, block_out_channels=(16, 32), attention_head_dim=8
    )
    diffusion.save_weights(tmp_path / "d.pt", diffusion.build_unet(dcfg), dcfg, {})
    paf.save_weights(tmp_path / "p.pt", paf.PerceptualAlignmentFilter(), 0.5, {})
    models = {"paf_weights": str(tmp_path / "p.pt"), "imagination_path": str(tmp_path / "d.pt")}
    runs = {}
    for p_goal in (0.9, 0.05):
        pol = VistaPolicy(**models, verifier="none")
        pol.verifier = _FixedVerifier(p_goal)
        pol.localizer.text.relevance = lambda obs: obs["test_mask"].astype(np.float32)
        pol.alignment.paf = _FixedFilter(1.0)  # the filter agrees fully: only the verifier doubts
        world = box_world.BoxWorld(
            room=(-1.0, -1.5, 3.0, 1.5), boxes=((1.6, -0.2, 0.0, 1.9, 0.2, 0.6),), target=0
        )
        actions, _, _ = run_episode(pol, world, max_steps=120)
        stops = [d for r in pol.episode_trace() for d in r["decisions"] if d["decision"] == "stop"]
        runs[p_goal] = (actions, [d["verdicts"]["STOP"] for d in stops])
    sure, doubt = runs[0.9], runs[0.05]
    assert sure[0][-1] == STOP_ACTION and sure[1][-1] == "accept"
    assert doubt[1][:3] == ["closer", "closer", "reject"]
    assert STOP_ACTION not in doubt[0]  # the rejected goal was never stopped at
