"""What every conversion shares: reading release files safely, the per-group count report, building a
transformers module from a name map, and writing the output folder atomically.

A conversion is planned first and written second. The plan (``Plan``) holds, per output part, the
transformers class, its config and the state dict it gets (every output tensor with the source
file and key it came from); planning works on meta tensors as well, so the paper-size shape map can
be checked without any weights. ``write_plan`` saves the parts into a folder of its own beside
``DIR`` (``.DIR.convert-<random>``) and renames it to ``DIR`` at the end, so a failed or killed
conversion leaves no half-written ``DIR``; it removes only what it created. An existing ``DIR`` is
replaced (``--force``) only when it is a converted folder (it holds ``conversion.json``).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import struct
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch


class CheckpointError(ValueError):
    """A release file that cannot be converted: missing, truncated, of another base, or a tensor
    missing or of the wrong shape. The message names the file (and the key)."""


# -- reading ------------------------------------------------------------------------------------------


@dataclass
class Source:
    """One release file: its role (the command-line option), path and tensors (flat name -> tensor)."""

    role: str
    path: Path
    state: dict[str, torch.Tensor]

    @property
    def name(self) -> str:
        return self.path.name


def read_torch(path: str | Path, role: str) -> Source:
    """``torch.load(weights_only=True)`` of a release ``.pth`` (memory-mapped when it is a zip archive,
    as every file saved by torch >= 1.6 is, so a GB-sized file is not read into memory).

    The tensors of a training checkpoint (LAVIS / MiniGPT-4 / Video-LLaMA) sit under ``["model"]``;
    LAVIS's ``eva_vit_g.pth`` is a bare state dict. Which of them a file is, is checked by the base.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{role}: no such file {path}")
    mmap = zipfile.is_zipfile(path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as e:  # noqa: BLE001 - every failure becomes one clear message naming the file
        raise CheckpointError(f"{role} {path}: {load_refusal(e)}") from None
    if isinstance(obj, dict) and isinstance(obj.get("model"), dict):
        obj = obj["model"]
    if not isinstance(obj, dict):
        raise CheckpointError(f"{role} {path}: holds a {type(obj).__name__}, not a state dict")
    state = {str(k): v for k, v in obj.items() if torch.is_tensor(v)}
    if not state:
        raise CheckpointError(f"{role} {path}: holds no tensors (top-level keys {sorted(map(str, obj))[:6]})")
    return Source(role, path, state)


def load_refusal(e: BaseException) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in one line: the Python global a pickle
    names (which nothing here will import or run), or the reader's error. torch's advice to load with
    ``weights_only=False`` -- which would run the file's code -- is never passed on."""
    text = str(e)
    m = re.search(r"GLOBAL ([\w.]+)", text)
    if m:
        return (f"refused: its pickle names the Python global {m.group(1)}, which is neither a tensor nor a plain "
                f"container (nothing in the file was run). Use the release's original file")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and "weights_only" not in ln
             and "arbitrary code" not in ln]
    detail = lines[0][:300] if lines else type(e).__name__
    return f"not a readable PyTorch checkpoint (truncated or corrupt): {type(e).__name__}: {detail}"


def file_record(path: Path) -> dict:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 24), b""):
            h.update(block)
    return {"path": str(path.resolve()), "bytes": path.stat().st_size, "sha256": h.hexdigest()}


def check_weight_files(folder: Path) -> list[Path]:
    """The weight files of a Hugging Face folder, each checked to be complete (a truncated download is
    named here, before transformers fails on it with a less specific message)."""
    files = sorted(folder.glob("*.safetensors")) or sorted(folder.glob("pytorch_model*.bin"))
    if not files:
        raise CheckpointError(f"{folder}: no *.safetensors or pytorch_model*.bin weight files")
    for index in folder.glob("*.index.json"):
        try:
            shards = set(json.loads(index.read_text())["weight_map"].values())
        except (ValueError, KeyError) as e:
            raise CheckpointError(f"{index}: not a readable shard index ({e})") from e
        absent = sorted(s for s in shards if not (folder / s).is_file())
        if absent:
            raise CheckpointError(f"{index}: lists shards that are absent: {absent}")
    for f in files:
        if f.suffix == ".safetensors":
            size = f.stat().st_size
            with open(f, "rb") as fh:
                raw = fh.read(8)
                n = struct.unpack("<Q", raw)[0] if len(raw) == 8 else -1
                header = fh.read(n) if 0 < n < size else b""
            try:
                meta = json.loads(header)
                end = max((v["data_offsets"][1] for k, v in meta.items() if k != "__metadata__"), default=0)
            except (ValueError, KeyError, TypeError) as e:
                raise CheckpointError(f"{f}: not a readable safetensors file (truncated or corrupt header)") from e
            if 8 + n + end != size:
                raise CheckpointError(f"{f}: truncated ({size} bytes, its header declares {8 + n + end})")
        elif not zipfile.is_zipfile(f):
            raise CheckpointError(f"{f}: not a complete PyTorch zip archive (truncated?)")
    return files


# -- the report -----------------------------------------------------------------------------------------


@dataclass
class Group:
    loaded: int = 0
    ignored: dict[str, int] = field(default_factory=dict)  # reason -> count
    missing: list[str] = field(default_factory=list)  # "file: key"


class Report:
    """Per output group: source tensors loaded, ignored by design (with the reason), missing."""

    def __init__(self):
        self.groups: dict[str, Group] = {}
        self.examples: dict[tuple[str, str], list[str]] = {}  # (group, reason) -> a few keys
        self.notes: list[str] = []

    def group(self, name: str) -> Group:
        return self.groups.setdefault(name, Group())

    def load(self, group: str, n: int = 1) -> None:
        self.group(group).loaded += n

    def ignore(self, group: str, reason: str, key: str) -> None:
        g = self.group(group)
        g.ignored[reason] = g.ignored.get(reason, 0) + 1
        ex = self.examples.setdefault((group, reason), [])
        if len(ex) < 3:
            ex.append(key)

    def miss(self, group: str, where: str) -> None:
        self.group(group).missing.append(where)

    def table(self) -> str:
        rows = [("group", "loaded", "ignored", "missing")]
        for name, g in self.groups.items():
            rows.append((name, str(g.loaded), str(sum(g.ignored.values())), str(len(g.missing))))
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
                 for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        ignored = [(n, r, c) for n, g in self.groups.items() for r, c in g.ignored.items()]
        if ignored:
            lines.append("ignored by design:")
            for name, reason, count in ignored:
                ex = ", ".join(self.examples[(name, reason)])
                lines.append(f"  {name}: {count} x {reason} (e.g. {ex})")
        missing = [m for g in self.groups.values() for m in g.missing]
        if missing:
            lines.append(f"missing ({len(missing)}): " + "; ".join(missing[:8]) + (" ..." if len(missing) > 8 else ""))
        for note in self.notes:
            lines.append(f"note: {note}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {
            "groups": {n: {"loaded": g.loaded, "ignored": dict(g.ignored), "missing": list(g.missing)}
                       for n, g in self.groups.items()},
            "notes": list(self.notes),
        }

    def raise_if_missing(self) -> None:
        missing = [m for g in self.groups.values() for m in g.missing]
        if missing:
            raise CheckpointError(
                f"{len(missing)} tensor(s) missing: " + "; ".join(missing[:8]) + (" ..." if len(missing) > 8 else "")
            )


# -- planning a part ------------------------------------------------------------------------------------


@dataclass
class Rule:
    """How one output tensor is made: from these source keys (of the merged namespace), with ``fn``."""

    srcs: tuple[str, ...]
    fn: Callable[..., torch.Tensor] | None = None  # None: the one source tensor as it is


@dataclass
class Part:
    """One output folder: a transformers class, its config, and its complete state dict."""

    folder: str
    model_cls: type
    config: object
    state: dict[str, torch.Tensor]
    extra_files: dict[str, dict[str, torch.Tensor]] = field(default_factory=dict)  # name -> tensors
    save_extra: Callable[[Path], None] | None = None  # e.g. tokenizers


@dataclass
class Plan:
    base: str
    parts: list[Part]
    report: Report
    inputs: dict[str, Path]
    paths: dict  # the overlay (hilmd_paths.yaml) relative to DIR, see ``overlay``
    meta: dict = field(default_factory=dict)


Namespace = dict[str, tuple[Source, torch.Tensor]]  # merged key -> (file it came from, tensor)


def expected_state(model_cls: type, config) -> dict[str, torch.Size]:
    """The names and shapes of the persistent tensors a transformers module of this config has."""
    with torch.device("meta"):
        model = model_cls(config)
    return {k: v.shape for k, v in model.state_dict().items()}


def build_state(group: str, expected: dict[str, torch.Size], rule_for: Callable[[str], Rule | None],
                names: Namespace, report: Report, used: set[str],
                home: Callable[[str], str]) -> dict[str, torch.Tensor]:
    """The state dict of one part: every expected tensor from its rule's sources, shapes checked.

    A source key that is absent is recorded as missing, as ``home(key)`` names it (the file and the
    key in it; the report raises after it is printed); a tensor of the wrong shape is an error at
    once, naming the file and key.
    """
    state = {}
    for dst, shape in expected.items():
        rule = rule_for(dst)
        if rule is None:
            raise CheckpointError(f"{group}: no source rule for the output tensor {dst} (a converter bug)")
        absent = [s for s in rule.srcs if s not in names]
        if absent:
            for s in absent:
                report.miss(group, home(s))
            continue
        tensors = [names[s][1] for s in rule.srcs]
        got = "; ".join(f"{home(s)} {tuple(names[s][1].shape)}" for s in rule.srcs)
        try:
            out = rule.fn(*tensors) if rule.fn is not None else tensors[0]
        except RuntimeError as e:
            raise CheckpointError(f"{got}: cannot be combined into {group}.{dst} ({e})") from e
        if tuple(out.shape) != tuple(shape):
            raise CheckpointError(
                f"{got} does not fit {group}.{dst} of shape {tuple(shape)} "
                f"(the config inferred from the files' other tensors)"
            )
        state[dst] = out
        for s in rule.srcs:
            if s not in used:
                used.add(s)
                report.load(group)
    return state


# Buffers a release saves beside its weights that no model loads: recomputed from the config.
KNOWN_BUFFERS = [
    ("buffers", r"(?:.*\.)?rotary_emb\.inv_freq$",
     "rotary position buffer (inv_freq), recomputed from the config by the LLM"),
]


def classify_leftovers(names: Namespace, used: set[str], reasons: list[tuple[str, str, str]],
                       report: Report) -> list[str]:
    """Every source tensor no part used: ignored by design (first matching ``(group, regex, reason)``)
    or unrecognised (returned, and counted under the ``unrecognised`` group)."""
    compiled = [(g, re.compile(p), r) for g, p, r in [*reasons, *KNOWN_BUFFERS]]
    unknown = []
    for key in names:
        if key in used:
            continue
        for group, pattern, reason in compiled:
            if pattern.match(key):
                report.ignore(group, reason, key)
                break
        else:
            report.ignore("unrecognised", f"not a parameter of the release model (its loader uses strict=False), "
                          f"from {names[key][0].name}", key)
            unknown.append(key)
    return unknown


# -- writing -----------------------------------------------------------------------------------------


def _cast(t: torch.Tensor, dtype: torch.dtype | None) -> torch.Tensor:
    if dtype is not None and t.is_floating_point():
        t = t.to(dtype)
    return t.contiguous()


def save_part(part: Part, root: Path, dtype: torch.dtype | None = None) -> None:
    """A transformers folder (``save_pretrained``) of ``part``, loaded strictly from its state first."""
    from safetensors.torch import save_file

    out = root / part.folder
    module = getattr(part, "module", None)
    if module is not None:  # a live module (the LLM of a BLIP-2 folder): its own save_pretrained
        if dtype is not None:
            module.to(dtype)
        module.save_pretrained(out)
        if part.save_extra is not None:
            part.save_extra(out)
        return
    with torch.device("meta"):
        model = part.model_cls(part.config)
    state = {k: _cast(v, dtype) for k, v in part.state.items()}
    # Separate storage for every tensor (safetensors refuses shared memory, e.g. views of one mmap).
    state = {k: v.clone() if v.untyped_storage().nbytes() != v.nbytes else v for k, v in state.items()}
    result = model.load_state_dict(state, strict=True, assign=True)
    assert not result.missing_keys and not result.unexpected_keys, result
    model.save_pretrained(out)
    for name, tensors in part.extra_files.items():
        save_file({k: _cast(v, dtype).clone() for k, v in tensors.items()}, str(out / name), metadata={"format": "pt"})
    if part.save_extra is not None:
        part.save_extra(out)


def overlay(plan: Plan, final: Path) -> dict:
    """The config overlay (hilmd_paths.yaml): absolute paths into the final DIR (or given folders)."""
    def resolve(v):
        if isinstance(v, dict):
            return {k: resolve(x) for k, x in v.items()}
        if isinstance(v, str) and v.startswith("DIR/"):
            return str((final / v[4:]).resolve())
        return v
    return {"model": {"init_args": resolve(plan.paths)}}


def _input_record(path: Path, hash_inputs: bool) -> dict:
    if not hash_inputs:
        return {"path": str(path.resolve())}
    if path.is_file():
        return file_record(path)
    files = [f for f in sorted(path.rglob("*")) if f.is_file()]
    return {"path": str(path.resolve()), "files": [file_record(f) | {"path": str(f.relative_to(path))} for f in files]}


def _replaceable(final: Path, force: bool) -> None:
    """``final`` may be written: absent, or (with ``force``) a folder an earlier conversion wrote."""
    if not final.exists() and not final.is_symlink():
        return
    if not force:
        raise CheckpointError(f"{final} exists; pass --force to replace it")
    if not final.is_dir() or final.is_symlink() or not (final / "conversion.json").is_file():
        raise CheckpointError(
            f"{final} exists and is not a converted folder (no conversion.json): it is never replaced, "
            f"even with --force; choose another --out or remove it yourself")


def write_plan(plan: Plan, out: str | Path, force: bool = False, dtype: torch.dtype | None = None,
               hash_inputs: bool = True) -> Path:
    """Write every part into a new folder of its own beside ``OUT``, then rename it to ``OUT`` (an
    existing ``OUT`` only with force, and only a converted folder). Removes nothing it did not create."""
    import tempfile

    import yaml

    final = Path(out).resolve()
    _replaceable(final, force)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.convert-", dir=final.parent))
    try:
        for part in plan.parts:
            save_part(part, tmp, dtype)
        (tmp / "hilmd_paths.yaml").write_text(
            f"# Written by python -m hilmd.checkpoints convert --base {plan.base}: compose it after the\n"
            f"# paper configs (--config {final / 'hilmd_paths.yaml'}).\n"
            + yaml.safe_dump(overlay(plan, final), sort_keys=False))
        record = {
            "base": plan.base,
            "inputs": {role: _input_record(p, hash_inputs) for role, p in plan.inputs.items()},
            "outputs": {part.folder: {"class": part.model_cls.__name__, "tensors": len(part.state),
                                      "extra": {n: sorted(t) for n, t in part.extra_files.items()}}
                        for part in plan.parts},
            "counts": plan.report.to_json(),
            "dtype": str(dtype).replace("torch.", "") if dtype is not None else "as in the inputs",
            "versions": {"torch": torch.__version__, "transformers": __import__("transformers").__version__},
            **plan.meta,
        }
        (tmp / "conversion.json").write_text(json.dumps(record, indent=2) + "\n")
        _replaceable(final, force)   # again: something may have appeared there while the parts were written
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=final.parent)) / final.name
            final.rename(old)
            try:
                tmp.rename(final)
            except BaseException:
                old.rename(final)   # the earlier conversion back in its place
                raise
            shutil.rmtree(old.parent)
        else:
            tmp.rename(final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)   # ours alone (a fresh name): nothing of the user's
        raise
    return final
