"""The LM reasoner backends, end to end with no downloads and no network beyond localhost.

``hf``: a tiny random LLaMA and tokenizer are built with :func:`build_tiny_llama`, saved into
``tmp_path`` and loaded back through the real transformers / peft code; a LoRA adapter trained on
traces that always answer "B" must move the model's own answer distribution towards B.

``openai``: a local ``ThreadingHTTPServer`` speaks the chat-completions protocol. Its answer is a
function of the request (the candidate whose description mentions "mask"), so the tests also check
that the shared prompt reached the server.
"""

from __future__ import annotations

import json
import math
import re
import socket
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytest.importorskip("peft")

from vista_mani.agents.vista.reasoning.base import (  # noqa: E402
    STAGES,
    STOP,
    SYSTEM,
    Candidate,
    ReasonerError,
    ReasoningInput,
    ReasoningOutput,
    build_prompt,
    format_response,
    parse_response,
)
from vista_mani.agents.vista.reasoning.hf import HFReasoner, render_chat  # noqa: E402
from vista_mani.agents.vista.reasoning.openai_client import OpenAIReasoner  # noqa: E402
from vista_mani.offline.reasoner_lora import (  # noqa: E402
    build_tiny_llama,
    evaluate_choices,
    finetune_lora,
)
from vista_mani.paths import MODELS_DIR  # noqa: E402

TRACE = {
    "goal grounding": "the red mug is on the kitchen counter",
    "perceptual verification": "the mask supports B",
    "decision justification": "B leads to the mug",
}


def make_input(i: int, mask_key: str = "B") -> ReasoningInput:
    """A hand-made step: candidates A, B, STOP; the one named ``mask_key`` carries the mask."""
    desc = {"A": "doorway on the left", "B": "hallway on the right", STOP: "stop here"}
    desc[mask_key] = f"region the mask highlights ({10 + i} % of pixels)"
    return ReasoningInput(
        instruction=f"find the red mug near counter {i}",
        candidates=tuple(Candidate(k, d) for k, d in desc.items()),
        attention=f"the mask highlights the right side ({10 + i} % of pixels)",
        caption="a kitchen with a red mug",
        history=(f"step {i}: moved forward",),
    )


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny_llm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("reasoner") / "llm"
    texts = [build_prompt(make_input(i), cot) for i in range(4) for cot in (True, False)]
    texts += [format_response(TRACE, k) for k in ("A", "B", STOP)]
    build_tiny_llama(path, texts, seed=0)
    return path


@pytest.fixture(scope="module")
def adapter(tiny_llm: Path) -> tuple[Path, dict]:
    out = tiny_llm.parent / "lora"
    examples = [
        {"prompt": build_prompt(make_input(i)), "response": format_response(TRACE, "B")}
        for i in range(8)
    ]
    report = finetune_lora(examples, str(tiny_llm), str(out), steps=60, lr=2e-2, progress=False)
    return out, report


# ---------------------------------------------------------------- hf


def test_hf_output_is_a_distribution_and_deterministic(tiny_llm: Path) -> None:
    r = HFReasoner(path=str(tiny_llm), max_new_tokens="32")
    inp = make_input(0)
    out = r.reason(inp)
    assert isinstance(out, ReasoningOutput) and out.backend == "hf"
    assert set(out.probs) == set(inp.keys)
    assert math.isclose(sum(out.probs.values()), 1.0, abs_tol=1e-9)
    assert all(0 < p < 1 for p in out.probs.values())
    assert out.choice in inp.keys
    # A random model rarely writes a valid answer; the fallback must then be visible.
    if parse_response(out.text, inp.keys)[1] is None:
        assert out.trace["parse"] == "fallback: argmax"
        assert out.choice == max(out.probs, key=out.probs.get)
    again = r.reason(inp)
    assert (again.choice, again.probs, again.text) == (out.choice, out.probs, out.text)
    short = r.reason(inp, cot=False)
    assert set(short.probs) == set(inp.keys) and short.choice in inp.keys
    assert r.describe()["path"] == str(tiny_llm)


def test_hf_lora_moves_probability_to_the_trained_answer(
    tiny_llm: Path, adapter: tuple[Path, dict]
) -> None:
    lora, report = adapter
    assert report["steps"] == 60 and report["final_loss"] < report["first_loss"]
    assert (lora / "adapter_config.json").exists()
    held_out = [(make_input(i), "B") for i in (20, 21)]
    base = HFReasoner(path=str(tiny_llm), max_new_tokens=64)
    tuned = HFReasoner(path=str(tiny_llm), lora=str(lora), max_new_tokens=64)
    inp = held_out[0][0]
    before, after = base.reason(inp), tuned.reason(inp)
    assert after.choice == "B"
    assert after.probs["B"] > before.probs["B"] + 0.2
    assert after.probs["B"] > 0.5
    ev_base = evaluate_choices(base, held_out)
    ev_tuned = evaluate_choices(tuned, held_out)
    assert ev_tuned["n"] == 2 and ev_tuned["accuracy"] == 1.0
    assert ev_tuned["mean_logprob_expert"] > ev_base["mean_logprob_expert"]


def test_hf_bad_options_raise(tmp_path: Path, tiny_llm: Path) -> None:
    missing = tmp_path / "no-such-model"
    with pytest.raises(ReasonerError, match=r"path=.*no-such-model"):
        HFReasoner(path=str(missing))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReasonerError, match=r"path=.*empty.*cannot load"):
        HFReasoner(path=str(tmp_path / "empty"))
    with pytest.raises(ReasonerError, match="path"):
        HFReasoner()
    with pytest.raises(ReasonerError, match=r"lora=.*nope"):
        HFReasoner(path=str(tiny_llm), lora=str(tmp_path / "nope"))
    with pytest.raises(ReasonerError, match="max_new_tokens"):
        HFReasoner(path=str(tiny_llm), max_new_tokens="many")


def test_render_chat_plain_and_template(tiny_llm: Path) -> None:
    from transformers import AutoTokenizer

    tok = AutoTokenizer.from_pretrained(str(tiny_llm), local_files_only=True)
    assert render_chat(tok, "sys", "hi") == "System: sys\nUser: hi\nAssistant:"
    tok.chat_template = (
        "{% for m in messages %}<{{ m['role'] }}>{{ m['content'] }}\n{% endfor %}"
        "{% if add_generation_prompt %}<assistant>{% endif %}"
    )
    assert render_chat(tok, "sys", "hi") == "<system>sys\n<user>hi\n<assistant>"


# ---------------------------------------------------------------- openai


def _answer(user: str) -> str:
    """The server's decision: the candidate whose description mentions "mask", else STOP."""
    for key, desc in re.findall(r"^([A-Z]+)\. (.*)$", user, re.M):
        if "mask" in desc:
            return key
    return STOP


def _keys(user: str) -> list[str]:
    return re.findall(r"^([A-Z]+)\. ", user, re.M)


def _logprobs(content: str, key: str, keys: list[str], drop_last: bool) -> dict:
    """Per-token logprobs as the OpenAI API writes them; the answer token's top list ranks the
    chosen key first, the other keys at -2, -3, ... and a non-key token last."""
    head = content[: content.rindex("Answer:")]
    toks = [*re.findall(r"[^\n]+|\n", head), "Answer", ":", " " + key]
    others = [k for k in keys if k != key][: -1 if drop_last else None]
    top = [{"token": " " + key, "logprob": -0.1}]
    top += [{"token": " " + k, "logprob": -2.0 - i} for i, k in enumerate(others)]
    top.append({"token": " the", "logprob": -6.0})
    entries = [
        {"token": t, "logprob": -0.05, "top_logprobs": [{"token": t, "logprob": -0.05}]}
        for t in toks[:-1]
    ]
    entries.append({"token": toks[-1], "logprob": -0.1, "top_logprobs": top})
    return {"content": entries}


class _Handler(BaseHTTPRequestHandler):
    """Routes by the first path segment: /lp, /lpmiss, /plain, /noanswer, /err, /junk."""

    requests: list[dict] = []

    def log_message(self, *args: object) -> None:  # keep pytest output clean
        pass

    def _send(self, code: int, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_POST(self) -> None:  # http.server names it
        variant = self.path.strip("/").split("/")[0]
        if not self.path.endswith("/v1/chat/completions"):
            return self._send(404, b'{"error": "not found"}')
        req = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        roles = [m.get("role") for m in req.get("messages", [])]
        if roles != ["system", "user"] or req.get("logprobs") is not True:
            return self._send(400, b'{"error": "need system+user messages and logprobs"}')
        _Handler.requests.append(req)
        if variant == "err":
            return self._send(500, b'{"error": "model crashed"}')
        if variant == "junk":
            return self._send(200, b"<html>not json")
        user = req["messages"][1]["content"]
        key = _answer(user)
        lines = [f"{s.capitalize()}: {key} is where the mask points" for s in STAGES]
        content = "\n".join([*lines, f"Answer: {key}"])
        if variant == "noanswer":
            content = "I am not sure where to go."
        choice: dict = {"index": 0, "message": {"role": "assistant", "content": content}}
        if variant in ("lp", "lpmiss"):
            choice["logprobs"] = _logprobs(content, key, _keys(user), variant == "lpmiss")
        body = {"id": "x", "object": "chat.completion", "model": req["model"], "choices": [choice]}
        return self._send(200, json.dumps(body).encode())


@pytest.fixture(scope="module")
def server() -> Iterator[str]:
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    t = threading.Thread(target=httpd.serve_forever, daemon=True)
    t.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def _softmax(d: dict[str, float]) -> dict[str, float]:
    z = sum(math.exp(v) for v in d.values())
    return {k: math.exp(v) / z for k, v in d.items()}


def test_openai_probs_from_logprobs(server: str) -> None:
    r = OpenAIReasoner(url=f"{server}/lp/v1/", model="tiny", timeout="5")
    out = r.reason(make_input(3, mask_key="B"))
    req = _Handler.requests[-1]
    assert req["model"] == "tiny" and req["messages"][0]["content"] == SYSTEM
    assert req["messages"][1]["content"] == build_prompt(make_input(3, mask_key="B"))
    assert out.choice == "B" and out.backend == "openai"
    expected = _softmax({"A": -2.0, "B": -0.1, STOP: -3.0})
    assert out.probs.keys() == expected.keys()
    assert all(math.isclose(out.probs[k], expected[k], rel_tol=1e-9) for k in expected)
    assert set(out.trace) == set(STAGES)
    # The answer follows the prompt: move the mask to A and the server (and reasoner) follow.
    assert r.reason(make_input(3, mask_key="A")).choice == "A"


def test_openai_missing_top_key_gets_floor(server: str) -> None:
    out = OpenAIReasoner(url=f"{server}/lpmiss/v1").reason(make_input(1))
    # STOP is absent from the top list: floor = lowest top logprob (-6) - 5.
    expected = _softmax({"A": -2.0, "B": -0.1, STOP: -11.0})
    assert all(math.isclose(out.probs[k], expected[k], rel_tol=1e-9) for k in expected)
    assert out.choice == "B"


def test_openai_without_logprobs_is_one_hot_and_says_so(server: str) -> None:
    out = OpenAIReasoner(url=f"{server}/plain/v1").reason(make_input(2, mask_key=STOP))
    assert out.choice == STOP
    assert out.probs == {"A": 0.0, "B": 0.0, STOP: 1.0}
    assert out.trace["probs"] == "one-hot: endpoint returned no logprobs"
    no_answer = OpenAIReasoner(url=f"{server}/noanswer/v1").reason(make_input(2))
    assert no_answer.choice == "A"
    assert no_answer.trace["parse"] == "fallback: no valid answer, first candidate"
    assert math.isclose(sum(no_answer.probs.values()), 1.0)


def test_openai_errors_raise_with_url(server: str) -> None:
    with pytest.raises(ReasonerError, match=r"/err/v1/chat/completions: HTTP 500.*crashed"):
        OpenAIReasoner(url=f"{server}/err/v1").reason(make_input(0))
    with pytest.raises(ReasonerError, match=r"/junk/v1/chat/completions: malformed JSON"):
        OpenAIReasoner(url=f"{server}/junk/v1").reason(make_input(0))
    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ReasonerError, match=rf"127\.0\.0\.1:{port}/v1.*unreachable"):
        OpenAIReasoner(url=f"http://127.0.0.1:{port}/v1", timeout=2).reason(make_input(0))
    with pytest.raises(ReasonerError, match="url"):
        OpenAIReasoner()
    with pytest.raises(ReasonerError, match="timeout"):
        OpenAIReasoner(url="http://127.0.0.1:1/v1", timeout="soon")


def test_shipped_reasoner_card_matches_the_files() -> None:
    """The card of `vista-mani train reasoner` says whether an LM ships; if it does, the shipped
    base + adapter load and answer with a distribution over the candidates."""
    models = MODELS_DIR
    card = json.loads((models / "reasoner_hf.json").read_text())
    ship_dir = models / "reasoner_hf"
    if not card["shipped"]:
        assert not (ship_dir / "lora").exists()
        assert (
            card["metrics_heldout"]["hf"]["accuracy"]
            <= card["metrics_heldout"]["rules"]["accuracy"]
        )
        return
    assert card["metrics_heldout"]["hf"]["accuracy"] > card["metrics_heldout"]["rules"]["accuracy"]
    size = sum(f.stat().st_size for f in ship_dir.rglob("*") if f.is_file())
    assert size < 10e6
    r = HFReasoner(path=str(ship_dir / "base"), lora=str(ship_dir / "lora"), max_new_tokens=96)
    inp = make_input(3)
    out = r.reason(inp)
    assert set(out.probs) == set(inp.keys) and out.choice in inp.keys
    assert math.isclose(sum(out.probs.values()), 1.0, abs_tol=1e-9)
