"""No list of part names and no dispatch on a part's name outside the registries.

The names a setting may take live in the registries (``hilmd/model/registry.py``); every tool reads
the specs there. This test walks the package and the tests with ``ast`` and fails on a registered
name used as data outside its registration: compared with something (``p.type == "video_qformer"``,
``encoder in (...)``, ``case "detr":``), or two names of one registry in one tuple / list / set /
dict literal (a hand-kept list of parts). A single name as a default or an argument (``encoder:
"hrs_resnet"``, ``build_backbone("hrs_resnet")``) is fine: it picks one part, it does not list them.
"""

from __future__ import annotations

import ast
from pathlib import Path

from hilmd.model.settings import REGISTRY_FIELDS

ROOT = Path(__file__).resolve().parents[1]

# (file, the line's text) -> why: strings that are not settings values there (data sharing a name)
ALLOWED = {
    ("hilmd/artifacts.py", 'kind == "resnet50"'): "stage 0's artifacts: the stand-in backbones it trains",
    ("hilmd/profiling/meta.py", 'part in ("resnet50", "vit_b")'): "stage 0's artifact folders a path names",
    ("hilmd/checkpoints/__init__.py", 'base in ("blip2", "instructblip")'): "the converter's releases (--base)",
    ("hilmd/checkpoints/hf.py", 'base == "blip2"'): "the converter's releases (--base)",
    ("hilmd/profiling/resolution.py", 'for encoder in ("hrs_resnet", "resnet50")'):
        "the rows of the paper's parameter table (Table training counts these two encoders)",
    ("hilmd/profiling/resolution.py", 'encoder == "resnet50" and training == "frozen"'):
        "the paper's parameter table: its frozen-parts row is the ResNet-50 model's",
    ("hilmd/sweeps/tune.py", 'args.scale != "none"'): "the scale overlay 'none', not an encoder",
    ("tests/test_artifacts.py", '"resnet50", "vit_b"'): "stage 0's artifact folders",
    ("hilmd/artifacts.py", 'BACKBONES = ("resnet50", "vit_b")'): "stage 0's stand-in backbones (its artifact folders)",
    ("hilmd/sweeps/report.py", '"resnet50": "ResNet-50-shaped"'): "stage 0's artifact folders (the report's stage-0 rows)",
    ("tests/test_artifacts.py", 'built_backbones(out) == ("resnet50",)'): "stage 0's artifact folders",
    ("tests/test_artifacts.py", 'rec["added"][0]["backbones"] == ["resnet50"]'): "stage 0's artifact folders",
    ("tests/test_artifacts.py", """artifacts/tiny-v3/vit_b"}']) == ("vit_b",)"""): "stage 0's artifact folders",
    ("tests/test_paper_options_output.py", 'for det in ("query_aware", "detr", "mlp")'):
        "the paper's rows (Tables qdh / eachmodule) name these three heads and what each reads",
    ("tests/test_paper_options_output.py", 'assert reads == {"query_aware": (True, True)'):
        "the paper's rows (Tables qdh / eachmodule) name these three heads and what each reads",
}


def _registries() -> list:
    return list({id(r): r for r in REGISTRY_FIELDS.values()}.values())


def _names(node, names: set[str]) -> list[str]:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and n.value in names]


def offences(source: str, registries, strict: bool = True) -> list[tuple[int, str]]:
    """(line, what) for each registered name used as a compared value or in a literal list of names.
    ``strict=False`` (the tests): one name compared (``assert det == "llm_vocab"``: a test about that
    part) is fine; a literal list of names, compared or not, is not."""
    out = []
    tree = ast.parse(source)
    for node in ast.walk(tree):
        for reg in registries:
            names = set(reg.names())
            if isinstance(node, ast.Compare):
                for side in [node.left, *node.comparators]:
                    if strict and isinstance(side, ast.Constant) and side.value in names or isinstance(
                            side, (ast.Tuple, ast.List, ast.Set)) and _names(side, names):
                        out.append((node.lineno, f"compares with {reg.kind} name(s) {_names(side, names)}"))
            elif isinstance(node, ast.MatchValue) and isinstance(node.value, ast.Constant) and node.value.value in names:
                out.append((node.lineno, f"case {node.value.value!r} ({reg.kind})"))
            elif isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                hits = [e.value for e in node.elts if isinstance(e, ast.Constant) and e.value in names]
                if len(hits) >= 2:
                    out.append((node.lineno, f"a list of {reg.kind} names {hits}"))
            elif isinstance(node, ast.Dict):
                hits = [k.value for k in node.keys if isinstance(k, ast.Constant) and k.value in names]
                if len(hits) >= 2:
                    out.append((node.lineno, f"a dict keyed by {reg.kind} names {hits}"))
    return sorted(set(out))


def test_no_part_name_lists_or_name_dispatch_outside_the_registries():
    registries = _registries()
    found = []
    for path in sorted([*(ROOT / "hilmd").rglob("*.py"), *(ROOT / "tests").rglob("*.py")]):
        rel = path.relative_to(ROOT).as_posix()
        if rel == "tests/test_no_part_names.py":
            continue
        text = path.read_text()
        lines = text.splitlines()
        found += [f"{rel}:{line}: {what}: {lines[line - 1].strip()}" for line, what in offences(text, registries, strict=rel.startswith("hilmd/"))
                  if not any(f == rel and snippet in lines[line - 1] for f, snippet in ALLOWED)]
    assert not found, "part names outside the registries (read the spec instead):\n" + "\n".join(found)


def test_the_check_sees_each_kind_of_offence():
    """The planted offences: each form the test must catch, and the forms it must leave alone."""
    regs = _registries()
    bad = {
        'if p.type == "video_qformer":\n    pass\n': "compares",
        'ok = encoder in ("resnet50", "resnet101")\n': "compares",
        'ENCODERS = ["hrs_resnet", "none"]\n': "a list",
        'CLS = {"clip": 1, "blip2": 2}\n': "a dict",
        'match kind:\n    case "detr":\n        pass\n': "case",
    }
    for src, what in bad.items():
        hits = offences(src, regs)
        assert any(what in h[1] for h in hits), (src, hits)
    assert offences('assert det == "llm_vocab"\n', regs, strict=False) == []   # a test about one part
    assert offences('if det in ("detr", "mlp"):\n    pass\n', regs, strict=False)
    good = ['encoder: str = "hrs_resnet"\n', 'build_backbone("hrs_resnet")\n', 'x = {"kind": "blip2"}\n',
            'DETECTORS.register("detr", spec)\n']
    for src in good:
        assert offences(src, regs) == [], src
