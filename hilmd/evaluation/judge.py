"""LLM judge: the paper's GPT-4o semantic-alignment score, 0 (lowest) to 5 (highest), averaged.

The paper's own prompt is a figure that is not in its source; the prompt here is ours
(``PROMPT_VERSION`` is part of the cache key, so changing the prompt never reuses old scores).

Any OpenAI-compatible chat-completions endpoint works. Settings from the environment:
``HILMD_JUDGE_URL`` (the endpoint, e.g. ``https://api.openai.com/v1/chat/completions``; a URL ending in
``/v1`` gets ``/chat/completions`` appended), ``HILMD_JUDGE_KEY`` (sent as ``Authorization: Bearer``;
never logged, printed, cached or written, and never sent elsewhere: redirects are not followed, an
HTTP 3xx stops the run), ``HILMD_JUDGE_MODEL`` (default ``gpt-4o``),
``HILMD_JUDGE_CACHE`` (cache folder; default ``$HILMD_HOME/cache/judge`` or ``~/.cache/hilmd/judge``).
HTTP uses only ``urllib`` (no new dependency).

Per sample: up to ``1 + max_retries`` HTTP attempts with exponential back-off
(``backoff * 2**attempt`` s) on connection errors, timeouts, HTTP 408/409/429/5xx and unreadable
JSON; an HTTP 400/401/403/404 stops the whole run (wrong URL, model or key: every call would fail).
A reply without exactly one readable integer in 0..5 is MALFORMED: asked again up to
``max_malformed_retries`` times, then counted. Successful scores are cached on disk under
sha256(model, prompt version, prediction, reference).

Reported: ``llm_judge`` = mean score over the samples that got a score (0–5, the paper's scale — NOT
×100), ``llm_judge_n_scored``, ``llm_judge_n_failed`` (HTTP failures after retries),
``llm_judge_n_malformed`` (malformed after retries), ``llm_judge_n_cached``; a sample with no
prediction at all scores 0 without a call and is included in the mean (``llm_judge_n_missing``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

PROMPT_VERSION = "rolisp-judge-v1"
SYSTEM_PROMPT = (
    "You are an expert evaluator of driving-scene descriptions. You compare a predicted description "
    "with a ground-truth description of the same scene and rate how well their meanings agree."
)
USER_TEMPLATE = """Each description names the most important risk object in a driving scene (its type, \
colour, position and behaviour), the ego car's intention, and a suggestion to the ego car.

Ground truth: {reference}
Prediction: {prediction}

Rate the semantic alignment of the prediction with the ground truth on an integer scale from 0 to 5:
5 = same risk object, same behaviour, same intention and same suggestion (wording may differ);
4 = one minor detail differs (e.g. a colour or a position word);
3 = the risk object is right but the intention or the suggestion is wrong, or several details differ;
2 = the risk object is only partly right (e.g. the right type but wrong behaviour and advice);
1 = a different risk object, with little else matching;
0 = unrelated, empty or nonsensical.
Answer with the integer only."""

_RETRY_STATUS = {408, 409, 425, 429, 500, 502, 503, 504}
_FATAL_STATUS = {400, 401, 403, 404}


@dataclass
class JudgeConfig:
    url: str
    model: str = "gpt-4o"
    key: str | None = field(default=None, repr=False)
    cache_dir: str | None = None
    timeout: float = 60.0
    max_retries: int = 4
    backoff: float = 1.0
    max_malformed_retries: int = 2
    workers: int = 4
    temperature: float = 0.0
    max_tokens: int = 16

    ENV_URL = "HILMD_JUDGE_URL"
    ENV_KEY = "HILMD_JUDGE_KEY"
    ENV_MODEL = "HILMD_JUDGE_MODEL"
    ENV_CACHE = "HILMD_JUDGE_CACHE"

    @classmethod
    def from_env(cls, **overrides) -> JudgeConfig:
        url = os.environ.get(cls.ENV_URL, "")
        if not url:
            raise RuntimeError(f"llm_judge needs an OpenAI-compatible chat-completions endpoint: set {cls.ENV_URL} "
                               f"(and {cls.ENV_KEY}, optionally {cls.ENV_MODEL}, {cls.ENV_CACHE})")
        kw = dict(url=url, key=os.environ.get(cls.ENV_KEY) or None,
                  model=os.environ.get(cls.ENV_MODEL) or "gpt-4o", cache_dir=os.environ.get(cls.ENV_CACHE) or None)
        kw.update(overrides)
        return cls(**kw)

    @property
    def endpoint(self) -> str:
        u = self.url.rstrip("/")
        return u + "/chat/completions" if u.endswith("/v1") else u

    def cache_path(self) -> Path:
        if self.cache_dir:
            return Path(self.cache_dir)
        home = os.environ.get("HILMD_HOME")
        return (Path(home) / "cache" if home else Path.home() / ".cache" / "hilmd") / "judge"


class JudgeError(RuntimeError):
    pass


# --------------------------------------------------------------------------------------------- parsing
def parse_score(text) -> int | None:
    """The 0..5 integer in a judge's reply, or ``None`` (malformed).

    Accepts "4", "Score: 4", "score = 4/5", "4/5", "4 out of 5", "**3**", "Rating: 3." and a lone number
    inside a sentence ("I would give it 2."). Several different numbers without a "score"/"/5" marker,
    a non-integer, or a number outside 0..5 is malformed.
    """
    if not isinstance(text, str):
        return None
    t = text.replace("*", " ").replace("`", " ").strip()
    patterns = (r"(?i)\b(?:score|rating|rate|rated|grade)\b\s*(?:is|of|:|=)?\s*" + r"(\d+(?:\.\d+)?)",
                r"(\d+(?:\.\d+)?)\s*(?:/|out of)\s*5\b")
    for pat in patterns:
        m = re.search(pat, t)
        if m:
            return _as_score(m.group(1))
    nums = set(re.findall(r"(?<![\w.])-?\d+(?:\.\d+)?(?![\w])", t))
    if len(nums) == 1:
        return _as_score(nums.pop())
    return None


def _as_score(s: str) -> int | None:
    try:
        v = float(s)
    except ValueError:
        return None
    if not v.is_integer() or not 0 <= v <= 5:
        return None
    return int(v)


# ------------------------------------------------------------------------------------------------ cache
def cache_key(model: str, prediction: str, reference: str) -> str:
    blob = json.dumps([model, PROMPT_VERSION, prediction, reference], ensure_ascii=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def _cache_get(cfg: JudgeConfig, key: str) -> int | None:
    p = cfg.cache_path() / key[:2] / f"{key}.json"
    try:
        return int(json.loads(p.read_text())["score"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _cache_put(cfg: JudgeConfig, key: str, score: int, reply: str) -> None:
    d = cfg.cache_path() / key[:2]
    d.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=d, delete=False, suffix=".tmp") as f:
        json.dump({"score": score, "model": cfg.model, "prompt_version": PROMPT_VERSION, "reply": reply}, f)
    os.replace(f.name, d / f"{key}.json")


# ------------------------------------------------------------------------------------------------- HTTP
def build_messages(prediction: str, reference: str) -> list[dict]:
    return [{"role": "system", "content": SYSTEM_PROMPT},
            {"role": "user", "content": USER_TEMPLATE.format(prediction=prediction, reference=reference)}]


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    """Follows no redirect. urllib would follow a 301/302/303 to any host, headers included: the
    ``Authorization: Bearer <key>`` would go to whoever the endpoint (or a proxy, a typo'd URL)
    redirects to. The 3xx comes back as an HTTPError and stops the run."""

    def redirect_request(self, req, fp, code, msg, headers, newurl):
        return None


_OPENER = urllib.request.build_opener(_NoRedirect)


def _post(cfg: JudgeConfig, prediction: str, reference: str) -> str:
    """One chat-completions request with retries and back-off; returns the reply text."""
    body = json.dumps({"model": cfg.model, "messages": build_messages(prediction, reference),
                       "temperature": cfg.temperature, "max_tokens": cfg.max_tokens}).encode()
    headers = {"Content-Type": "application/json"}
    if cfg.key:
        headers["Authorization"] = f"Bearer {cfg.key}"
    last = "no attempt"
    for attempt in range(cfg.max_retries + 1):
        if attempt:
            time.sleep(cfg.backoff * 2 ** (attempt - 1))
        req = urllib.request.Request(cfg.endpoint, data=body, headers=headers, method="POST")
        try:
            with _OPENER.open(req, timeout=cfg.timeout) as r:
                data = json.loads(r.read().decode("utf-8"))
            return str(data["choices"][0]["message"]["content"])
        except urllib.error.HTTPError as e:
            if 300 <= e.code < 400:
                raise JudgeError(f"judge endpoint {cfg.endpoint} answered HTTP {e.code} (a redirect to "
                                 f"{e.headers.get('Location')!r}), which is not followed: the key is sent to the "
                                 f"configured URL only; set {JudgeConfig.ENV_URL} to the final URL") from None
            if e.code in _FATAL_STATUS:
                raise JudgeError(f"judge endpoint {cfg.endpoint} answered HTTP {e.code} {e.reason} "
                                 f"(check {JudgeConfig.ENV_URL}, {JudgeConfig.ENV_MODEL}, {JudgeConfig.ENV_KEY})") from None
            last = f"HTTP {e.code}"
            if e.code not in _RETRY_STATUS and e.code < 500:
                break
        except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as e:
            last = f"{type(e).__name__}: {getattr(e, 'reason', e)}"
        except (ValueError, KeyError, IndexError, TypeError) as e:
            last = f"unreadable reply ({type(e).__name__})"
        log.warning("judge request failed (%s), attempt %d/%d", last, attempt + 1, cfg.max_retries + 1)
    raise ConnectionError(last)


def judge_one(cfg: JudgeConfig, prediction: str, reference: str) -> tuple[str, int | None]:
    """``("cached"|"scored"|"malformed"|"failed", score)`` for one pair."""
    key = cache_key(cfg.model, prediction, reference)
    hit = _cache_get(cfg, key)
    if hit is not None:
        return "cached", hit
    for _ in range(cfg.max_malformed_retries + 1):
        try:
            reply = _post(cfg, prediction, reference)
        except ConnectionError:
            return "failed", None
        score = parse_score(reply)
        if score is not None:
            _cache_put(cfg, key, score, reply)
            return "scored", score
        log.warning("malformed judge reply: %r", reply[:200])
    return "malformed", None


def judge_scores(predictions: Sequence[str], references: Sequence[str], cfg: JudgeConfig,
                 missing: Sequence[bool] | None = None) -> dict:
    if len(predictions) != len(references):
        raise ValueError(f"{len(predictions)} predictions but {len(references)} references")
    missing = list(missing) if missing is not None else [False] * len(predictions)
    todo = [i for i, m in enumerate(missing) if not m]
    results: dict[int, tuple[str, int | None]] = {}
    with ThreadPoolExecutor(max_workers=max(1, cfg.workers)) as pool:
        for i, r in zip(todo, pool.map(lambda i: judge_one(cfg, predictions[i], references[i]), todo)):
            results[i] = r
    judged = [s for st, s in results.values() if s is not None]
    scores = judged + [0] * sum(missing)
    count = lambda st: sum(1 for v in results.values() if v[0] == st)  # noqa: E731
    return {
        "llm_judge": sum(scores) / len(scores) if scores else None,
        "llm_judge_n_scored": len(judged),
        "llm_judge_n_failed": count("failed"),
        "llm_judge_n_malformed": count("malformed"),
        "llm_judge_n_cached": count("cached"),
        "llm_judge_n_missing": sum(missing),
        "llm_judge_model": cfg.model,
        "llm_judge_prompt_version": PROMPT_VERSION,
    }
