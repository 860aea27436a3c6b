"""Caption metrics through pycocoevalcap: PTB tokenizer, then BLEU, METEOR, ROUGE-L, CIDEr (and SPICE).

The scores are pycocoevalcap's, computed the way ``pycocoevalcap.eval.COCOEvalCap.evaluate`` does:
every sample is its own key with its own reference(s) and one hypothesis, both sides go through
``PTBTokenizer`` (lower-case, punctuation removed), and each scorer sees the whole split at once
(CIDEr-D's document frequencies come from the split's references). Values here are pycocoevalcap's
raw scores (0..1, CIDEr 0..10); ``compute_metrics`` multiplies them by 100.

Efficiency (Java start-up is the cost; see ``CaptionScorer``):
- one PTB tokenizer call for references and hypotheses together (its output is line by line, so
  this equals two separate calls);
- one METEOR process per ``CaptionScorer``; ``compute_metrics`` makes one per call unless it is given
  a scorer to reuse (a training run may keep one alive across validation epochs).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

# Characters that the Java PTB lexer treats as line ends. pycocoevalcap replaces only "\n" and
# then pairs output lines with inputs by position, so any of these inside a caption would shift
# every later caption onto the wrong key. They are replaced by a space (a caption that contains
# none of them is passed through unchanged, so the scores stay pycocoevalcap's).
_LINE_BREAKS = re.compile("[\r\n\u2028\u2029\u000b\u000c\u0085]")

CAPTION_METRICS = ("bleu", "meteor", "rouge_l", "cider", "spice")


def clean_caption(text: str) -> str:
    return _LINE_BREAKS.sub(" ", text)


def ptb_tokenize(refs: Sequence[Sequence[str]], hyps: Sequence[str]) -> tuple[dict, dict]:
    """Tokenize references and hypotheses in ONE PTBTokenizer call.

    Returns ``(gts, res)``: ``{i: [tokenized ref, ...]}`` and ``{i: [tokenized hyp]}`` keyed by the
    sample's position, the input pycocoevalcap's scorers expect.
    """
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    if len(refs) != len(hyps):
        raise ValueError(f"{len(refs)} reference lists but {len(hyps)} hypotheses")
    merged: dict = {}
    for i, rs in enumerate(refs):
        merged[("ref", i)] = [{"caption": clean_caption(r)} for r in rs]
    for i, h in enumerate(hyps):
        merged[("hyp", i)] = [{"caption": clean_caption(h)}]
    out = PTBTokenizer().tokenize(merged)
    gts = {i: out[("ref", i)] for i in range(len(refs))}
    res = {i: out[("hyp", i)] for i in range(len(hyps))}
    for i, rs in enumerate(refs):
        if len(gts[i]) != len(rs) or len(res[i]) != 1:
            raise RuntimeError(f"PTB tokenizer output misaligned at sample {i}")
    return gts, res


@dataclass
class SpiceConfig:
    """Where SPICE's requirements are: a Java 8 ``java`` binary and the Stanford CoreNLP 3.6.0 jars.

    ``corenlp_dir`` must hold ``stanford-corenlp-3.6.0.jar`` and ``stanford-corenlp-3.6.0-models.jar``
    (from ``stanford-corenlp-full-2015-12-09.zip``). SPICE 1.0 runs only on Java 8. Nothing is
    downloaded: pycocoevalcap's own ``Spice()`` would fetch CoreNLP at construction, so it is not used;
    its jar is run with the same arguments and its output averaged the same way (mean of ``All.f``).
    """

    java: str
    corenlp_dir: str
    cache_dir: str | None = None
    max_heap: str = "8G"

    ENV_JAVA = "HILMD_SPICE_JAVA"
    ENV_CORENLP = "HILMD_CORENLP_DIR"
    ENV_CACHE = "HILMD_SPICE_CACHE"
    JARS = ("stanford-corenlp-3.6.0.jar", "stanford-corenlp-3.6.0-models.jar")

    @classmethod
    def from_env(cls) -> SpiceConfig | None:
        java, corenlp = os.environ.get(cls.ENV_JAVA), os.environ.get(cls.ENV_CORENLP)
        if not java and not corenlp:
            return None
        return cls(java=java or "", corenlp_dir=corenlp or "", cache_dir=os.environ.get(cls.ENV_CACHE))

    def problems(self) -> list[str]:
        """What is missing for SPICE to run (empty when everything is in place)."""
        out = []
        if not self.java:
            out.append(f"no Java 8 binary given (set {self.ENV_JAVA} or SpiceConfig.java)")
        else:
            exe = shutil.which(self.java) or (self.java if os.path.isfile(self.java) else None)
            if exe is None:
                out.append(f"Java binary {self.java!r} not found")
            else:
                try:
                    v = subprocess.run([exe, "-version"], capture_output=True, text=True, timeout=60)
                    text = v.stderr + v.stdout
                except (OSError, subprocess.TimeoutExpired) as e:
                    text = f"<failed: {e}>"
                if not re.search(r'version "1\.8', text):
                    first = text.strip().splitlines()[0] if text.strip() else "no output"
                    out.append(f"SPICE 1.0 needs Java 8, but {self.java} -version says: {first}")
        if not self.corenlp_dir:
            out.append(f"no Stanford CoreNLP 3.6.0 folder given (set {self.ENV_CORENLP} or "
                       f"SpiceConfig.corenlp_dir) holding {', '.join(self.JARS)}")
        else:
            for jar in self.JARS:
                if not (Path(self.corenlp_dir) / jar).is_file():
                    out.append(f"{jar} not found in {self.corenlp_dir}")
        return out


def _spice_missing_message(cfg: SpiceConfig | None) -> str:
    if cfg is None:
        return ("SPICE was asked for but is not configured: it needs a Java 8 binary and the Stanford "
                f"CoreNLP 3.6.0 jars ({', '.join(SpiceConfig.JARS)}); set {SpiceConfig.ENV_JAVA} and "
                f"{SpiceConfig.ENV_CORENLP} or pass spice=SpiceConfig(java=..., corenlp_dir=...)")
    return "SPICE cannot run: " + "; ".join(cfg.problems())


def check_spice(cfg: SpiceConfig | None) -> SpiceConfig:
    if cfg is None or cfg.problems():
        raise RuntimeError(_spice_missing_message(cfg))
    return cfg


def spice_score(cfg: SpiceConfig, gts: Mapping, res: Mapping) -> float:
    """Mean SPICE F-score (``All.f``) over the samples, as pycocoevalcap's ``Spice.compute_score``."""
    import numpy as np
    import pycocoevalcap.spice as spice_pkg

    spice_dir = Path(spice_pkg.__file__).parent
    ids = sorted(gts.keys())
    data = [{"image_id": i, "test": res[i][0], "refs": list(gts[i])} for i in ids]
    classpath = os.pathsep.join([str(spice_dir / "spice-1.0.jar"), str(spice_dir / "lib" / "*")]
                                + [str(Path(cfg.corenlp_dir) / j) for j in SpiceConfig.JARS])
    with tempfile.TemporaryDirectory(prefix="hilmd-spice-") as tmp:
        inp, outp = Path(tmp) / "in.json", Path(tmp) / "out.json"
        inp.write_text(json.dumps(data))
        cmd = [cfg.java, f"-Xmx{cfg.max_heap}", "-cp", classpath, "edu.anu.spice.SpiceScorer",
               str(inp), "-out", str(outp), "-subset", "-silent"]
        if cfg.cache_dir:
            cmd += ["-cache", cfg.cache_dir]
        subprocess.run(cmd, check=True, cwd=spice_dir)
        results = json.loads(outp.read_text())

    def f(x):
        try:
            return float(x)
        except (TypeError, ValueError):
            return float("nan")

    return float(np.mean(np.array([f(r["scores"]["All"]["f"]) for r in results])))


class CaptionScorer:
    """pycocoevalcap's scorers, with the METEOR Java process started once and reused.

    Measured on a shared 2-core machine: METEOR's start-up (JVM + paraphrase tables) ~9 s (up to ~20 s
    under load), then ~4 s for 2,544 captions; one PTB tokenizer call ~0.25 s (JVM start included);
    BLEU / ROUGE-L / CIDEr on 2,544 captions 0.5 / 0.4 / 1.0 s; the whole ``compute_metrics`` on the
    official val split ~17 s (~38 s under load). Use as a context manager or call ``close()``.
    """

    def __init__(self, start: bool = False):
        self._meteor = None
        if start:
            self.start()

    def start(self) -> CaptionScorer:
        """Launch the METEOR JVM now, without waiting for it: its ~9 s start-up then overlaps whatever
        runs before the first ``score`` (e.g. generation over the validation split)."""
        _ = self.meteor
        return self

    @property
    def meteor(self):
        if self._meteor is None:
            from pycocoevalcap.meteor.meteor import Meteor

            self._meteor = Meteor()
        return self._meteor

    def close(self) -> None:
        m, self._meteor = self._meteor, None
        if m is not None:
            with m.lock:
                if m.meteor_p.stdin:
                    m.meteor_p.stdin.close()
                m.meteor_p.kill()
                m.meteor_p.wait()

    def __enter__(self) -> CaptionScorer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def score(self, refs: Sequence[Sequence[str]], hyps: Sequence[str], metrics: Sequence[str],
              spice: SpiceConfig | None = None) -> dict[str, float]:
        """Raw pycocoevalcap scores (not ×100) of ``metrics`` ⊆ ``CAPTION_METRICS`` over the split.

        Returns keys ``bleu1``..``bleu4``, ``meteor``, ``rouge_l``, ``cider``, ``spice`` as asked.
        """
        from pycocoevalcap.bleu.bleu import Bleu
        from pycocoevalcap.cider.cider import Cider
        from pycocoevalcap.rouge.rouge import Rouge

        unknown = set(metrics) - set(CAPTION_METRICS)
        if unknown:
            raise ValueError(f"unknown caption metrics {sorted(unknown)}; known: {CAPTION_METRICS}")
        if "spice" in metrics:
            check_spice(spice)
        if not hyps:
            raise ValueError("no samples to score")
        gts, res = ptb_tokenize(refs, hyps)
        out: dict[str, float] = {}
        if "bleu" in metrics:
            bleu, _ = Bleu(4).compute_score(gts, res, verbose=0)
            out.update({f"bleu{k + 1}": float(b) for k, b in enumerate(bleu)})
        if "meteor" in metrics:
            out["meteor"] = float(self.meteor.compute_score(gts, res)[0])
        if "rouge_l" in metrics:
            out["rouge_l"] = float(Rouge().compute_score(gts, res)[0])
        if "cider" in metrics:
            out["cider"] = float(Cider().compute_score(gts, res)[0])
        if "spice" in metrics:
            out["spice"] = spice_score(spice, gts, res)
        return out
