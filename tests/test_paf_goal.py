"""The goal-conditioned Perceptual Alignment Filter (format vista_mani.paf/2) on tiny inputs."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vista_mani.agents.vista.models import paf  # noqa: E402

VOCAB = ("mug", "alarm", "clock", "a", "the", "red")


def _model(seed: int = 0) -> paf.PerceptualAlignmentFilter:
    torch.manual_seed(seed)
    m = paf.PerceptualAlignmentFilter(vocab=VOCAB)
    with torch.no_grad():  # FiLM starts as the identity: give it weights so text can act
        m.film.weight.normal_(0, 0.5)
    return m.eval()


def test_the_goal_text_changes_the_map():
    m = _model()
    x = torch.rand(1, 3, 112, 112)
    with torch.no_grad():
        mug = m(x, x, x, goal=m.encode_goal("mug"))
        clock = m(x, x, x, goal=m.encode_goal("alarm clock"))
        none = m(x, x, x, goal=m.encode_goal(None))
        default = m(x, x, x)
    assert not torch.allclose(mug, clock, atol=1e-3)
    assert not torch.allclose(mug, none, atol=1e-3)
    assert torch.equal(none, default)  # goal=None is the learned no-text vector
    assert m.encode_goal("mug").shape == (1, m.cfg.embed)


def test_the_imagined_inputs_change_the_map_with_the_text_fixed():
    m = _model(1)
    o, sd, inp = torch.rand(3, 1, 3, 112, 112)
    g = m.encode_goal("mug")
    with torch.no_grad():
        a = m(o, sd, inp, goal=g)
        b = m(o, torch.rand_like(sd), torch.rand_like(inp), goal=g)
        cached = m(o, goal=g, imagined_features=m.encode_imagined(sd, inp))
    assert not torch.allclose(a, b, atol=1e-3)
    assert torch.allclose(a, cached, atol=1e-5)


def test_unknown_words_map_to_unk_and_the_goal_shape_is_checked():
    m = _model()
    assert m.word_id("mug") == 1 and m.word_id("zebra") == paf.UNK == 0
    assert paf.words("The Alarm-Clock!") == ["the", "alarm", "clock"]
    with torch.no_grad():
        a, b = m.encode_goal("zebra"), m.encode_goal("giraffe")
        assert torch.equal(a, b)  # both are only UNK
        assert not torch.equal(a, m.encode_goal(None))
        batch = m.encode_goals(["mug", None, "red mug"])
    assert torch.equal(batch[1:2], m.encode_goal(None))
    assert torch.allclose(batch[0:1], m.encode_goal("mug"))
    x = torch.rand(2, 3, 112, 112)
    with pytest.raises(ValueError, match="goal must be"):
        m(x, x, x, goal=torch.zeros(3, m.cfg.embed))


def test_save_load_round_trip_keeps_the_vocabulary(tmp_path):
    m = _model(2)
    x = torch.rand(1, 3, 112, 112)
    size = paf.save_weights(tmp_path / "paf.pt", m, 0.35, {"note": "test"})
    assert 0 < size < 8e6
    m2, thr = paf.load_weights(tmp_path / "paf.pt")
    assert thr == 0.35 and m2.vocab == VOCAB and m2.word_id("clock") == 3
    with torch.no_grad():
        a = torch.sigmoid(m(x, x, x, goal=m.encode_goal("red mug")))
        b = torch.sigmoid(m2(x, x, x, goal=m2.encode_goal("red mug")))
    assert torch.allclose(a, b, atol=2e-2)  # fp16 storage


def test_a_format_1_file_names_the_file_and_says_retrain(tmp_path):
    p = tmp_path / "old_paf.pt"
    torch.save({"format": "vista_mani.paf/1", "config": {}, "state": {}, "threshold": 0.2}, p)
    with pytest.raises(ValueError, match=r"old_paf\.pt.*paf/1.*retrain.*vista-mani train paf"):
        paf.load_weights(p)
    torch.save({"format": "something else"}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a vista_mani PAF checkpoint"):
        paf.load_weights(tmp_path / "foreign.pt")


def test_init_from_copies_matching_tensors_only(tmp_path):
    from vista_mani.offline.paf_train import init_from

    src = _model(3)
    paf.save_weights(tmp_path / "src.pt", src, 0.5, {})
    dst = paf.PerceptualAlignmentFilter(vocab=("other", "words"))
    n = init_from(dst, tmp_path / "src.pt")
    assert n > 0
    assert torch.allclose(dst.proj.weight, src.proj.weight, atol=1e-2)
    assert dst.word_emb.weight.shape[0] == 3  # another vocabulary: its embeddings are kept


def test_a_few_training_steps_on_a_tiny_batch_reduce_the_loss():
    """The trainer's batch path (flips, blanking, goal texts) on a synthetic goal set."""
    from vista_mani.offline.paf_train import build_vocab, dress, goal_batch

    rng = np.random.default_rng(0)
    n = 4
    obs = rng.integers(0, 255, (n, 64, 64, 3), dtype=np.uint8)
    mask = np.zeros((n, 64, 64), bool)
    mask[0, 10:30, 10:30] = mask[2, 30:50, 20:40] = True
    obs[mask] = [250, 20, 20]
    gs = {
        "obs": obs,
        "mask": mask,
        "goal": np.array(["mug", "alarm clock", "mug", "alarm clock"]),
        "sd": rng.integers(0, 255, (n, 16, 16, 3), dtype=np.uint8),
        "inpaint": obs.copy(),
    }
    vocab = build_vocab(gs["goal"].tolist(), ["red", "unk"])
    assert "unk" not in vocab and vocab[:3] == ["mug", "alarm", "clock"]
    assert dress("mug", ["red"], np.random.default_rng(1)).endswith("mug")
    torch.manual_seed(0)
    m = paf.PerceptualAlignmentFilter(paf.PAFConfig(image_size=32, out_size=16), vocab=vocab)
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    idx = np.arange(n)
    losses = []
    for _ in range(25):
        m.train()
        o, sd, inp, tgt = goal_batch(m, gs, idx, rng, blank=np.array([0, 0, 1, 0], bool))
        loss = paf.loss_fn(m(o, sd, inp, goal=m.encode_goals(gs["goal"].tolist())), tgt)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-3:]) < 0.7 * np.mean(losses[:3])
    assert m.word_emb.weight.grad is not None and m.word_emb.weight.grad.abs().sum() > 0


def test_swap_metrics():
    from vista_mani.offline.paf_train import swap_metrics

    true = np.zeros((2, 4, 4), bool)
    true[:, :2, :2] = True
    p = true.astype(np.float32)
    moved = np.zeros_like(p)
    moved[:, 2:, 2:] = 1.0
    same = swap_metrics(p, p, true, 0.5)
    assert same["changed_share"] == 0.0 and same["iou_before"] == same["iou_after"] == 1.0
    sw = swap_metrics(p, moved, true, 0.5)
    assert sw["changed_share"] == 1.0 and sw["iou_after"] == 0.0 and sw["n"] == 2
