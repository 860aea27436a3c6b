"""The LLM judge against a scripted OpenAI-compatible server on 127.0.0.1 (http.server in a thread)."""

from __future__ import annotations

import json
import logging
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from hilmd.evaluation import compute_metrics
from hilmd.evaluation.judge import JudgeConfig, JudgeError, judge_scores, parse_score

KEY = "sk-test-SECRET-0123456789"


class _Handler(BaseHTTPRequestHandler):
    def log_message(self, *a):  # keep test output clean
        pass

    def do_POST(self):
        srv = self.server
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        if self.headers.get("Authorization") != f"Bearer {KEY}":
            self.send_response(401)
            self.end_headers()
            return
        prompt = body["messages"][-1]["content"]
        pred = prompt.split("Prediction: ")[1].split("\n")[0]
        with srv.lock:
            srv.calls[pred] = srv.calls.get(pred, 0) + 1
            n = srv.calls[pred]
            srv.models.add(body["model"])
        if pred.startswith("FLAKY") and n == 1:
            self.send_response(503)
            self.end_headers()
            return
        if pred.startswith("DOWN"):
            self.send_response(500)
            self.end_headers()
            return
        reply = {"GOOD": "Score: 4", "FLAKY": "**3**", "BAD": "The prediction is mostly fine.",
                 "HIGH": "7/5", "FRACTION": "4/5", "LATE": "I'd say 2."}
        if pred.startswith("FIXED"):  # malformed first, then good
            content = "hmm" if n == 1 else "5"
        else:
            content = next(v for k, v in reply.items() if pred.startswith(k))
        out = json.dumps({"choices": [{"message": {"role": "assistant", "content": content}}]}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)


@pytest.fixture
def server():
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    srv.calls, srv.models, srv.lock = {}, set(), threading.Lock()
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def _cfg(server, tmp_path, **kw):
    return JudgeConfig(url=f"http://127.0.0.1:{server.server_address[1]}/v1", key=KEY, model="judge-x",
                       cache_dir=str(tmp_path / "cache"), backoff=0.01, max_retries=2, max_malformed_retries=1,
                       timeout=5, **kw)


@pytest.mark.parametrize("text,score", [
    ("4", 4), ("Score: 4", 4), ("score = 3/5", 3), ("4/5", 4), ("**3**", 3), ("Rating: 0.", 0),
    ("5 out of 5", 5), ("I would give it 2.", 2), (" 1\n", 1), ("Score: 4.0", 4),
    ("Score: 6", None), ("7/5", None), ("3.5", None), ("-1", None), ("", None), ("no idea", None),
    ("between 2 and 3", None), (None, None),
])
def test_parse_score(text, score):
    assert parse_score(text) == score


def test_judge_good_malformed_retry_and_cache(server, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    cfg = _cfg(server, tmp_path)
    preds = ["GOOD one", "BAD one", "FLAKY one", "HIGH one", "FIXED one", "FRACTION one", "LATE one", "DOWN one"]
    refs = ["there is red car."] * len(preds)
    m = judge_scores(preds, refs, cfg)
    # scored: GOOD 4, FLAKY 3 (after one 503), FIXED 5 (after one malformed), FRACTION 4, LATE 2
    assert m["llm_judge"] == pytest.approx((4 + 3 + 5 + 4 + 2) / 5)
    assert m["llm_judge_n_scored"] == 5
    assert m["llm_judge_n_malformed"] == 2  # BAD and HIGH (out of range), each asked twice
    assert m["llm_judge_n_failed"] == 1  # DOWN: 500 on every attempt
    assert m["llm_judge_n_cached"] == 0
    assert server.calls["FLAKY one"] == 2 and server.calls["BAD one"] == 2 and server.calls["HIGH one"] == 2
    assert server.calls["GOOD one"] == 1 and server.calls["FIXED one"] == 2
    assert server.calls["DOWN one"] == 3  # 1 + max_retries
    assert server.models == {"judge-x"}

    # second run: every good score from the cache, no new call for them
    before = dict(server.calls)
    m2 = judge_scores(preds, refs, cfg)
    assert m2["llm_judge"] == pytest.approx(m["llm_judge"])
    assert m2["llm_judge_n_cached"] == 5
    for p in ("GOOD one", "FLAKY one", "FIXED one", "FRACTION one", "LATE one"):
        assert server.calls[p] == before[p]
    assert server.calls["BAD one"] == 4  # malformed results are not cached

    # a different model is a different cache key
    cfg_y = _cfg(server, tmp_path)
    cfg_y.model = "judge-y"
    m3 = judge_scores(["GOOD one"], ["there is red car."], cfg_y)
    assert m3["llm_judge_n_cached"] == 0 and server.calls["GOOD one"] == 2

    # the key is never logged nor written into the cache
    assert KEY not in caplog.text
    for f in (tmp_path / "cache").rglob("*"):
        if f.is_file():
            assert KEY not in f.read_text()
    assert KEY not in repr(cfg)


def test_judge_through_compute_metrics_env(server, tmp_path, monkeypatch):
    monkeypatch.setenv("HILMD_JUDGE_URL", f"http://127.0.0.1:{server.server_address[1]}/v1/chat/completions")
    monkeypatch.setenv("HILMD_JUDGE_KEY", KEY)
    monkeypatch.setenv("HILMD_JUDGE_MODEL", "judge-env")
    monkeypatch.setenv("HILMD_JUDGE_CACHE", str(tmp_path / "c"))
    anns = [{"id": i, "caption": "there is red car.", "boxes": [0, 0, 1, 1]} for i in range(3)]
    preds = [{"id": 0, "caption": "GOOD a"}, {"id": 1, "caption": "LATE b"}]  # id 2 missing -> 0
    m = compute_metrics(anns, preds, metrics=["llm_judge"])
    assert m["llm_judge"] == pytest.approx((4 + 2 + 0) / 3)
    assert m["llm_judge_n_missing"] == 1 and m["n_missing"] == 1
    assert server.models == {"judge-env"}
    assert KEY not in json.dumps(m)


def test_wrong_key_stops_and_missing_url_is_clear(server, tmp_path, monkeypatch):
    cfg = _cfg(server, tmp_path)
    cfg.key = "wrong"
    with pytest.raises(JudgeError, match="HTTP 401") as e:
        judge_scores(["GOOD"], ["x"], cfg)
    assert "wrong" not in str(e.value)
    monkeypatch.delenv("HILMD_JUDGE_URL", raising=False)
    with pytest.raises(RuntimeError, match="HILMD_JUDGE_URL"):
        compute_metrics([{"id": 0, "caption": "x"}], [], metrics=["llm_judge"])
