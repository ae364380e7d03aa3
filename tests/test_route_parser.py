"""The route-instruction parsers (agents/nav/route_parser.py), their data and their measurement."""

from __future__ import annotations

import json

import pytest
import torch

from vista_mani.agents.nav import route_parser as rp
from vista_mani.agents.nav.sub_instructions import SubInstruction
from vista_mani.envs.episodes.language import instructions as ins
from vista_mani.offline import route_parser_data as rd
from vista_mani.offline import route_parser_measure as rm

pytestmark = pytest.mark.usefixtures("one_torch_thread")

EXAMPLE = (
    "Turn around and walk out of the kitchen. Walk through the doorway to the living room, and "
    "then go by the charred open-shelf TV stand. Stop when you reach the small baseball bat."
)
EXAMPLE_GOLD = [
    SubInstruction("turn", direction="around"),
    SubInstruction("leave", room="kitchen"),
    SubInstruction("enter", room="living room"),
    SubInstruction("pass", landmark="charred open-shelf TV stand"),
    SubInstruction("stop", landmark="small baseball bat"),
]
# verbs and function phrases that no phrasing table of instructions.py uses (written for this test)
UNSEEN = (
    "Spin around and depart the kitchen. Proceed into the living room, then stroll past the red "
    "sofa on your left. Come to a halt beside the small baseball bat."
)
UNSEEN_GOLD = [
    SubInstruction("turn", direction="around"),
    SubInstruction("leave", room="kitchen"),
    SubInstruction("enter", room="living room"),
    SubInstruction("pass", landmark="red sofa", side="left"),
    SubInstruction("stop", landmark="small baseball bat"),
]
GARBAGE = ("", "   ", "xqzt vbnm, plokij!!", "1234 ... ???", "ÇİŞ ñandú — ☃", "the the the .")


@pytest.fixture(scope="module")
def learned():
    return rp.make_route_parser("learned")


def test_learned_parses_the_issue_example_exactly(learned):
    assert learned.parse(EXAMPLE) == EXAMPLE_GOLD


def test_rules_baseline_parses_the_train_grammar_but_not_an_unseen_phrasing(learned):
    rules = rp.make_route_parser("rules")
    assert rules.parse(EXAMPLE) == EXAMPLE_GOLD
    got = rules.parse(UNSEEN)
    assert got != UNSEEN_GOLD
    assert SubInstruction("leave", room="kitchen") not in got  # "depart" is no rule's verb
    assert learned.parse(UNSEEN) == UNSEEN_GOLD


@pytest.mark.parametrize("text", GARBAGE)
def test_garbage_parses_to_nothing(learned, text):
    assert learned.parse(text) == []
    assert rp.RulesRouteParser().parse(text) == []


def test_landmark_without_a_clause_gives_a_stop_guess(learned):
    got = learned.parse("the red sofa")
    assert [s.kind for s in got] == ["stop"] and got[0].landmark == "red sofa"


def test_odd_and_long_text_never_raises(learned):
    assert isinstance(learned.parse(EXAMPLE * 40), list)  # beyond MAX_TOKENS: truncated
    assert isinstance(learned.parse("Stop by the İ red sofa."), list)  # lower() changes length


def _tiny_model(vocab: list[str]) -> rp.RouteTagger:
    torch.manual_seed(3)
    cfg = rp.TaggerConfig(vocab_size=len(vocab) + 2, buckets=64, word_dim=8, char_dim=4, hidden=8)
    model = rp.RouteTagger(cfg)
    with torch.no_grad():
        model.grams.weight.normal_()  # zero-initialised otherwise: make the round trip see it
    return model.eval()


def test_tiny_model_round_trips_save_and_load(tmp_path):
    vocab = ["kitchen", "leave", "the"]
    model = _tiny_model(vocab)
    path = tmp_path / "tiny.pt"
    size = rp.save_weights(path, model, vocab, {"data_hash": "abc"})
    assert size == path.stat().st_size
    loaded = rp.LearnedRouteParser(path)
    assert loaded.meta == {"data_hash": "abc"} and loaded.card == {}
    before = rp.LearnedRouteParser(model=model, vocab=vocab)
    text = "Leave the kitchen, then stop by the sofa."
    for a, b in zip(before.tag(text)[2], loaded.tag(text)[2], strict=True):
        assert torch.equal(a, b)
    assert before.parse(text) == loaded.parse(text)


def test_corrupt_or_missing_weights_raise_naming_the_file(tmp_path):
    bad = tmp_path / "route_parser.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(rp.RouteParserError, match="route_parser.pt"):
        rp.LearnedRouteParser(bad)
    other = tmp_path / "other.pt"
    torch.save({"format": "something else"}, other)
    with pytest.raises(rp.RouteParserError, match="other.pt.*not a route-parser"):
        rp.make_route_parser("learned", weights=other)
    with pytest.raises(rp.RouteParserError, match="missing.pt.*does not exist"):
        rp.LearnedRouteParser(tmp_path / "missing.pt")
    with pytest.raises(rp.RouteParserError, match="'nope'.*learned"):
        rp.make_route_parser("nope")


def test_shipped_weights_are_small_and_match_their_card():
    path = rp.default_weights_path()
    card = json.loads(path.with_suffix(".json").read_text())
    assert path.stat().st_size < 5e6 and card["weights_bytes"] == path.stat().st_size
    _, vocab, meta = rp.load_weights(path)
    assert meta["data_hash"] == card["data"]["data_hash"] and card["vocabulary"] == len(vocab)
    for split in ("heldout", "proxy", "val_unseen"):
        assert set(card["measurements"][split]) >= {"learned", "rules"}


def test_rules_rooms_are_the_generators_room_names():
    assert set(rp.ROOMS) == set(ins.ROOM_NAMES.values())


# ----------------------------------------------------------------------------- data
def test_proxy_phrasings_are_held_out_of_the_train_table():
    train, proxy = rd.split_phrasings(ins.PHRASINGS)
    for key, options in ins.PHRASINGS.items():
        if isinstance(options, dict):
            for d, o in options.items():
                assert set(train[key][d]) | set(proxy[key][d]) == set(o)
                assert not set(train[key][d]) & set(proxy[key][d]) and proxy[key][d]
        else:
            assert set(train[key]) | set(proxy[key]) == set(options)
            assert not set(train[key]) & set(proxy[key]) and proxy[key]


def test_encode_aligns_clauses_and_slots_to_tokens():
    text = "Face left, then exit the kitchen. Stop by the red TV stand in the bedroom."
    labels = [
        dict(ins.sub_instruction("turn", direction="left"), clause="face left"),
        dict(ins.sub_instruction("leave", room="kitchen"), clause="exit the kitchen"),
        dict(
            ins.sub_instruction("stop", landmark="red TV stand", room="bedroom"),
            clause="stop by the red TV stand in the bedroom",
        ),
    ]
    e = rd.encode(text, labels)
    tag = dict(zip(e.words, zip(e.clause, e.slot, e.direction, strict=True), strict=False))
    c, s = rp.CLAUSE_TAGS, rp.SLOT_TAGS
    assert c[tag["face"][0]] == "B-turn" and rp.DIR_TAGS[tag["face"][2]] == "left"
    assert c[tag["then"][0]] == "O" and c[tag["exit"][0]] == "B-leave"
    assert s[tag["kitchen"][1]] == "B-ROOM" and s[tag["bedroom"][1]] == "B-ROOM"
    assert [s[tag[w][1]] for w in ("red", "tv", "stand")] == ["B-LM", "I-LM", "I-LM"]
    assert c[tag["in"][0]] == "I-stop" and s[tag["in"][1]] == "O"
    with pytest.raises(rd.RouteDataError, match="Face left"):
        rd.encode(text, [dict(labels[0], clause="turn right")])


# ----------------------------------------------------------------------------- measure
class _Fixed:
    name = "fixed"

    def __init__(self, out):
        self.out = out

    def parse(self, text):
        return list(self.out)


def test_measure_counts_exact_sequences_and_clause_matches():
    gold = [g.to_dict() for g in EXAMPLE_GOLD]
    eps = [{"instructions": [EXAMPLE, EXAMPLE], "sub_instructions": [gold, gold]}]
    perfect = rm.measure(_Fixed(EXAMPLE_GOLD), eps)
    assert perfect["exact_sequence"] == 1.0 and perfect["clause"]["f1"] == 1.0
    wrong_side = [
        *EXAMPLE_GOLD[:3],
        SubInstruction("pass", landmark=EXAMPLE_GOLD[3].landmark, side="left"),
        EXAMPLE_GOLD[4],
    ]
    m = rm.measure(_Fixed(wrong_side[1:]), eps)  # one clause missing, one with a wrong field
    assert m["exact_sequence"] == 0.0
    assert m["clause"]["precision"] == 0.75 and m["clause"]["recall"] == 0.6
    assert m["clause_kind_only"]["precision"] == 1.0 and m["clause_kind_only"]["recall"] == 0.8
    assert m["f1_per_kind"]["turn"] == 0.0 and m["f1_per_kind"]["stop"] == 1.0
    reordered = rm.measure(_Fixed(EXAMPLE_GOLD[::-1]), eps)
    assert reordered["exact_sequence"] == 0.0 and reordered["clause"]["f1"] == 1.0


# ----------------------------------------------------------------------------- training
EXAMPLE_CLAUSES = (
    "turn around",
    "walk out of the kitchen",
    "walk through the doorway to the living room",
    "go by the charred open-shelf TV stand",
    "stop when you reach the small baseball bat",
)


def _tiny_data(path):
    labels = [
        dict(g.to_dict(), clause=c) for g, c in zip(EXAMPLE_GOLD, EXAMPLE_CLAUSES, strict=True)
    ]
    rec = {"scene": "s", "instructions": [EXAMPLE], "sub_instructions": [labels]}
    sets = {k: [dict(rec, id=f"{k}_{i}") for i in range(3)] for k in rd.SETS}
    return rd.write_sets(path, sets, ["s"], {})


def test_training_is_seeded_and_resumes_bit_exactly(tmp_path):
    from vista_mani.offline import route_parser_train as rt

    manifest = _tiny_data(tmp_path / "data")
    base = dict(data=str(tmp_path / "data"), steps=4, eval_every=2, batch=2, measure_val=False)
    base.update(hidden=8, word_dim=8, char_dim=4, time_limit_min=0.0)

    def run(name, resume=False, **kw):
        work = tmp_path / name
        cfg = rt.TrainConfig(**base, out=str(tmp_path / f"{name}.pt"), work=str(work), **kw)
        card = rt.train(cfg, resume=resume, progress=False)
        # the last step's state (the shipped best one may be an early evaluation's)
        return card, torch.load(work / "checkpoint.pt", weights_only=False)["model"]

    card, a = run("a")
    _, b = run("b")
    run("c", stop_at=2)
    card_c, c = run("c", resume=True)
    assert card["data"]["data_hash"] == manifest["hash"] and card_c["steps"] == 4
    assert {"heldout", "proxy", "proxy_words"} == set(card["measurements"])
    for k in a:
        assert torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]), k
    _, d = run("d", seed=1)
    assert not all(torch.equal(a[k], d[k]) for k in a)  # the seed matters
