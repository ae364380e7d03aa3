"""The ``openai`` reasoner: any OpenAI-compatible chat endpoint (vLLM, llama.cpp server, ollama).

Standard library only (``urllib.request`` + ``json``), so serving a large LM elsewhere adds no
dependency here. The prompt is the shared :data:`SYSTEM` + :func:`build_prompt`; the answer is
read with the shared :func:`parse_response`.

The choice distribution comes from the endpoint's ``logprobs`` when it returns them: the
``top_logprobs`` of the token right after "Answer:", restricted to the candidate keys (keys not in
the top list get a floor of the list's lowest log-prob minus 5) and renormalised. Without logprobs
the distribution is a one-hot on the parsed answer, and ``trace["probs"]`` says so, so a flat
zero-entropy signal to the scheduler is never mistaken for a confident model.

Transport and protocol failures (connection refused, timeout, HTTP error, malformed JSON) raise
:class:`ReasonerError` with the URL and the reason. A well-formed reply whose text names no valid
key does not raise, because one bad step should not end an episode: the choice is the logprob
argmax when logprobs exist, else the first candidate, and ``trace["parse"]`` records the fallback
(with no logprobs either, ``probs`` is then uniform, the honest "no information" signal).
"""

from __future__ import annotations

import http.client
import json
import math
import os
import re
import urllib.error
import urllib.request
from typing import Any

from vista_mani.agents.vista.reasoning.base import (
    SYSTEM,
    Reasoner,
    ReasonerError,
    ReasoningInput,
    ReasoningOutput,
    build_prompt,
    parse_response,
)

# Same cue parse_response accepts, so the logprob token read is the one the parser reads.
_CUE = re.compile(r"answer\s*[:\-]", re.I)
_STRIP = " \t\r\n*:.-"
FLOOR_MARGIN = 5.0


def _softmax(logps: dict[str, float]) -> dict[str, float]:
    m = max(logps.values())
    ex = {k: math.exp(v - m) for k, v in logps.items()}
    z = sum(ex.values())
    return {k: v / z for k, v in ex.items()}


def _match_key(token: str, keys: list[str]) -> str | None:
    """The key a token stands for: exact (" B" -> "B"), or the one key it is a prefix of (a
    tokenizer that writes "STOP" as "ST" + "OP")."""
    t = token.strip(_STRIP).upper()
    if not t:
        return None
    up = {k.upper(): k for k in keys}
    if t in up:
        return up[t]
    hits = [k for k in keys if k.upper().startswith(t)]
    return hits[0] if len(hits) == 1 else None


def _answer_entry(entries: list[dict], keys: list[str]) -> dict | None:
    """The logprob entry of the first non-blank token after the last "Answer:" cue (or, with no
    cue, the last token that is a valid key on its own)."""
    tokens = [str(e.get("token", "")) for e in entries]
    text = "".join(tokens)
    cues = list(_CUE.finditer(text))
    if cues:
        end, pos = cues[-1].end(), 0
        for e, t in zip(entries, tokens, strict=True):
            start, pos = pos, pos + len(t)
            if pos > end and t[max(0, end - start) :].strip(_STRIP):
                return e
        return None
    for e, t in zip(reversed(entries), reversed(tokens), strict=True):
        if _match_key(t, keys) is not None:
            return e
    return None


def probs_from_logprobs(entries: list[dict], keys: list[str]) -> dict[str, float] | None:
    """Candidate distribution from ``choices[0].logprobs.content``, or None if it has none."""
    entry = _answer_entry(entries, keys)
    if entry is None:
        return None
    tops = list(entry.get("top_logprobs") or [])
    tops.append({"token": entry.get("token", ""), "logprob": entry.get("logprob")})
    best: dict[str, float] = {}
    seen: list[float] = []
    for t in tops:
        lp = t.get("logprob")
        if not isinstance(lp, (int, float)) or math.isnan(lp):
            continue
        lp = max(float(lp), -1e4)  # some servers write -inf / -9999 for impossible tokens
        seen.append(lp)
        k = _match_key(str(t.get("token", "")), keys)
        if k is not None:
            best[k] = max(best.get(k, -math.inf), lp)
    if not best:
        return None
    floor = min(seen) - FLOOR_MARGIN
    return _softmax({k: best.get(k, floor) for k in keys})


class OpenAIReasoner(Reasoner):
    """Chat completions at ``url`` (e.g. http://127.0.0.1:8000/v1).

    Options (strings accepted, as from ``--agent-opt``): ``url`` (required), ``model``
    ("default"), ``api_key`` (env ``OPENAI_API_KEY`` or "none"), ``timeout`` (60 s),
    ``max_tokens`` (160), ``temperature`` (0).
    """

    name = "openai"

    def __init__(
        self,
        url: str | None = None,
        model: str = "default",
        api_key: str | None = None,
        timeout: float | str = 60,
        max_tokens: int | str = 160,
        temperature: float | str = 0,
    ):
        if url is None or not str(url).strip():
            raise ReasonerError(
                "openai: option url (base URL like http://host:8000/v1) is required"
            )
        base = str(url).strip().rstrip("/")
        if not re.match(r"^https?://", base):
            raise ReasonerError(f"openai: option url={url!r} must start with http:// or https://")
        self.url = base if base.endswith("/chat/completions") else base + "/chat/completions"
        self.model = str(model)
        self.api_key = api_key if api_key else os.environ.get("OPENAI_API_KEY", "none")
        try:
            self.timeout = float(timeout)
            self.max_tokens = int(max_tokens)
            self.temperature = float(temperature)
        except (TypeError, ValueError) as e:
            raise ReasonerError(
                f"openai: options timeout={timeout!r} max_tokens={max_tokens!r} "
                f"temperature={temperature!r} must be numbers"
            ) from e
        if self.timeout <= 0 or self.max_tokens < 1:
            raise ReasonerError("openai: options timeout must be > 0 and max_tokens >= 1")

    def describe(self) -> dict:
        return {
            "backend": self.name,
            "url": self.url,
            "model": self.model,
            "max_tokens": self.max_tokens,
            "temperature": self.temperature,
        }

    def _post(self, body: dict) -> dict:
        req = urllib.request.Request(
            self.url,
            data=json.dumps(body).encode(),
            headers={
                "Content-Type": "application/json",
                "Authorization": f"Bearer {self.api_key}",
            },
            method="POST",
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                raw = r.read()
        except urllib.error.HTTPError as e:
            detail = e.read()[:300].decode(errors="replace")
            raise ReasonerError(f"openai: {self.url}: HTTP {e.code} {e.reason}: {detail}") from e
        except urllib.error.URLError as e:
            raise ReasonerError(f"openai: {self.url}: unreachable ({e.reason})") from e
        except (OSError, http.client.HTTPException) as e:
            raise ReasonerError(f"openai: {self.url}: {type(e).__name__}: {e}") from e
        try:
            data = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ReasonerError(
                f"openai: {self.url}: malformed JSON reply ({e}): {raw[:200]!r}"
            ) from e
        if not isinstance(data, dict):
            raise ReasonerError(f"openai: {self.url}: reply is not a JSON object: {raw[:200]!r}")
        return data

    def reason(self, inp: ReasoningInput, cot: bool = True) -> ReasoningOutput:
        keys = inp.keys
        if not keys:
            raise ReasonerError("openai: ReasoningInput has no candidates")
        data = self._post(
            {
                "model": self.model,
                "messages": [
                    {"role": "system", "content": SYSTEM},
                    {"role": "user", "content": build_prompt(inp, cot)},
                ],
                "max_tokens": self.max_tokens,
                "temperature": self.temperature,
                "logprobs": True,
                "top_logprobs": 5,
                "stream": False,
            }
        )
        try:
            ch: Any = data["choices"][0]
            text = ch["message"]["content"] or ""
            if not isinstance(text, str):
                raise TypeError(f"content is {type(text).__name__}")
        except (KeyError, IndexError, TypeError) as e:
            raise ReasonerError(
                f"openai: {self.url}: no choices[0].message.content in reply ({e!r})"
            ) from e
        trace, choice = parse_response(text, keys)
        entries = (ch.get("logprobs") or {}).get("content") if isinstance(ch, dict) else None
        probs = probs_from_logprobs(entries, keys) if isinstance(entries, list) else None
        if choice is None:
            if probs is not None:
                choice = max(keys, key=lambda k: probs[k])
                trace["parse"] = "fallback: no valid answer, argmax of logprobs"
            else:
                choice = keys[0]
                probs = {k: 1 / len(keys) for k in keys}
                trace["parse"] = "fallback: no valid answer, first candidate"
                trace["probs"] = "uniform: no valid answer and no logprobs"
        elif probs is None:
            probs = {k: float(k == choice) for k in keys}
            trace["probs"] = (
                "one-hot: endpoint returned no logprobs"
                if not entries
                else "one-hot: no candidate key in the answer token's top_logprobs"
            )
        return ReasoningOutput(
            choice=choice, probs=probs, trace=trace, text=text, backend=self.name
        )
