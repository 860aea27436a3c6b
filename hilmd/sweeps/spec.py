"""Reading a sweep: the W&B sweep file, its sibling paper file, and the grid's cells.

The sweep file (``sweeps/<name>.yaml``) is a W&B sweep config and nothing else. Its ``command`` is::

    ${env} python -m hilmd.cli fit --config configs/hilmd.yaml [--config configs/data/X.yaml]
        --config configs/scale/paper.yaml --test_after_fit=true ${args}

The local runner builds each cell's command from that command as a W&B agent does: the command's
words up to ``${args}`` (the scale overlay replaced by the one asked for), then the grid's values in
the order of ``parameters``, where the agent puts ``${args}``. One composition order, so:

    model, data configs  ->  scale overlay  ->  the grid's values (base configs, row files, keys)

A grid value always wins over the scale (the resolution sweep's ``hr_size``), and a base
(``configs/base/*.yaml``) wins over the scale on the keys it sets: a base chooses an architecture
(``projection.type: qformer``, ``spatial.enabled: false``) and sets no size, so the scale overlay
still shrinks it (widths, depths, weights paths). ``agent_args`` is the W&B agent's command;
a test checks that every cell resolves to the same config through both.

* a dotted parameter (``model.init_args.spatial.num_p_adapters: 3``) becomes ``--key=value``;
* the ``config`` parameter (a table whose rows differ in several keys) names a YAML file:
  a file under ``sweeps/`` is a *row file*, a flat map of dotted keys, inlined as ``--key=value``
  (so that the scale's value map applies to it too); any other file (``configs/base/*.yaml``) is
  passed as ``--config``. W&B passes both as ``--config=<file>``, which LightningCLI composes the
  same way at the same place (jsonargparse reads dotted keys in config files).

The paper file (``sweeps/<name>.paper.yaml``) holds the table as printed::

    kind: paper-table              # paper-table | paper-figure | table (one of the project's own)
    table: tab:numberofim
    caption: ...
    columns:                       # in the paper's order
      - {key: bleu4, header: B4}   # key: a metrics-JSON key (DESIGN §6), or ``avg`` = (B4 + mIoU) / 2
    rows:
      - label: "1"
        cell: {model.init_args.spatial.num_p_adapters: 1}    # grid values that make this row
        paper: {bleu4: 55.4, miou: 52.6, avg: 54.0}
      - {label: LLaVA-1.5, run: false, paper: {...}}          # a system the project does not build
      - {label: BLIP-2 above, delta: [BLIP-2 + SPS, BLIP-2], paper: {...}}   # a printed difference A - B
      - label: independent          # not run: two run rows' metrics merged per seed (tab:joint)
        compose: {captions: caption task, boxes: detection task}
        paper: {...}
    scale_values:                  # optional: paper value -> value at a smaller scale
      tiny: {data.init_args.hr_size: {1000: 256, 400: 128}}   # a mapping value as a key: '{"depths": [3, 4]}'

    notes: [...]
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

SCALES = ("smoke", "tiny", "paper")
# What a paper file shows: its top-level ``kind`` (required), and the make target prefix each kind
# gets (mk/sweeps.mk reads the same line). ``paper-table``: a table of the paper (``table:`` is its
# LaTeX label, the paper's numbers are checked against it, ``make table-<name>``, one of ``make
# tables``); ``paper-figure``: a figure of the paper (``make figure-<name>``, a rule of its own in
# mk/sweeps.mk, one of ``make tables``); ``table``: a table of the project's own, beyond the paper
# (``make table-<name>``: e.g. trends, the paper's findings side by side).
KINDS = {"paper-table": "table", "paper-figure": "figure", "table": "table"}
OF_THE_PAPER = ("paper-table", "paper-figure")
SCALE_CONFIG = "configs/scale/{scale}.yaml"
ROW_PARAM = "config"
_SCALE_RE = re.compile(r"(^|/)configs/scale/[^/]+\.ya?ml$")

# The top-level keys of W&B's sweep schema (wandb/sweeps: config/schema.json, additionalProperties
# false), and the parameter forms a grid sweep may use.
WANDB_TOP_LEVEL = {
    "apiVersion",
    "kind",
    "controller",
    "description",
    "program",
    "job",
    "docker_image_uri",
    "entity",
    "project",
    "method",
    "command",
    "name",
    "run_cap",
    "metric",
    "early_terminate",
    "parameters",
}
_PARAM_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


class SweepError(ValueError):
    """A sweep or paper file that cannot be run as written."""


# ----------------------------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------------------------
def wandb_violations(config: dict) -> list[str] | None:
    """Violations found by W&B's own sweep-config validation, or ``None`` when it is not installed.

    ``wandb sweep`` (local controller) calls ``sweeps.schema_violations_from_proposed_config``
    from the ``wandb[sweeps]`` extra (``wandb_controller._WandbController._validate``); it needs
    the packages ``sweeps`` and ``jsonschema``.
    """
    try:
        import sweeps  # the wandb[sweeps] extra
    except ImportError:
        return None
    return list(sweeps.schema_violations_from_proposed_config(config))


def structural_violations(config: Any) -> list[str]:
    """The part of W&B's sweep schema that our files rely on, checked without the extra.

    Top level: a mapping with only schema keys, ``method`` and ``parameters`` required; every
    parameter name matches the schema's pattern and is a constant (``value``) or categorical
    (``values``, non-empty) parameter; ``command`` a list. For the local runner: ``method: grid``,
    ``command`` runs ``hilmd.cli fit`` and ends in ``${args}``.
    """
    out: list[str] = []
    if not isinstance(config, dict):
        return ["the sweep config is not a mapping"]
    extra = sorted(set(config) - WANDB_TOP_LEVEL)
    if extra:
        out.append(f"additional top-level properties are not allowed: {extra}")
    for key in ("method", "parameters"):
        if key not in config:
            out.append(f"'{key}' is a required property")
    if config.get("method") != "grid":
        out.append(f"method must be grid (got {config.get('method')!r})")
    params = config.get("parameters")
    if not isinstance(params, dict) or not params:
        out.append("parameters must be a non-empty mapping")
        params = {}
    for name, spec in params.items():
        if not isinstance(name, str) or not _PARAM_NAME.match(name):
            out.append(f"parameter name {name!r} does not match {_PARAM_NAME.pattern}")
        if not isinstance(spec, dict):
            out.append(f"parameter {name!r} is not a mapping")
            continue
        keys = set(spec) - {"distribution"}
        if keys == {"value"}:
            if spec.get("distribution", "constant") != "constant":
                out.append(f"parameter {name!r}: a value's distribution must be constant")
        elif keys == {"values"}:
            values = spec["values"]
            if not isinstance(values, list) or not values:
                out.append(f"parameter {name!r}: values must be a non-empty list")
            if spec.get("distribution", "categorical") != "categorical":
                out.append(f"parameter {name!r}: values' distribution must be categorical")
        else:
            out.append(
                f"parameter {name!r}: a grid parameter has exactly 'value' or 'values' (got {sorted(spec)})"
            )
    if "metric" in config:
        metric = config["metric"]
        if (
            not isinstance(metric, dict)
            or "name" not in metric
            or set(metric) - {"name", "goal", "target", "impute", "impute_while_running"}
        ):
            out.append("metric must be a mapping with 'name' (and optionally goal/target)")
        elif metric.get("goal", "minimize") not in ("minimize", "maximize"):
            out.append("metric.goal must be minimize or maximize")
    for key in ("name", "description", "program", "project", "entity"):
        if key in config and not isinstance(config[key], str):
            out.append(f"'{key}' must be a string")
    command = config.get("command")
    if not isinstance(command, list):
        out.append("command must be a list")
    else:
        words = [str(c) for c in command]
        if words[:1] != ["${env}"] or words[-1:] != ["${args}"]:
            out.append("command must start with ${env} and end with ${args}")
        if "hilmd.cli" not in words or "fit" not in words:
            out.append("command must run `python -m hilmd.cli fit`")
    return out


# ----------------------------------------------------------------------------------------------
# the sweep
# ----------------------------------------------------------------------------------------------
@dataclass
class Row:
    label: str
    cell: dict[str, Any] | None  # grid values that identify the row; None for rows not run
    paper: dict[str, Any]
    run: bool = True
    group: str | None = None
    note: str | None = None
    x: float | None = None  # a figure's abscissa (``plot: {kind: line}``)
    series: str | None = None  # a figure's curve
    delta: list[str] | None = None  # a printed difference row: [row A, row B] = A - B
    # a row of two separately trained models, not run itself: {captions: row A, boxes: row B} takes,
    # seed by seed, the caption metrics of A and the box metrics of B (hilmd.evaluation.metrics.BOX_KEYS)
    compose: dict[str, str] | None = None
    typo: str | None = None  # a misprinted label, transcribed as printed
    inconsistent: list[str] = field(default_factory=list)  # printed numbers that do not add up (e.g. avg)

    def matches(self, params: dict[str, Any]) -> bool:
        return self.cell is not None and all(_same(params.get(k), v) for k, v in self.cell.items())


@dataclass
class Cell:
    """One grid point at one scale and seed."""

    sweep: str
    params: dict[str, Any]  # the grid's values (sweep-file keys)
    label: str
    scale: str
    seed: int
    config_files: list[str]  # the command's configs, then config-file cell values
    overrides: dict[str, Any]  # dotted keys passed as --key=value (after the scale overlay)
    flags: list[str]  # the command's own flags (e.g. --test_after_fit=true)
    fingerprint: dict[str, Any] = field(default_factory=dict)
    # the grid's values as arguments after the scale overlay, in parameter order (W&B's ${args})
    grid_args: list[str] | None = None
    base_configs: list[str] | None = None  # the command's own configs (before the scale overlay)

    @property
    def key(self) -> str:
        blob = json.dumps(self.fingerprint, sort_keys=True, default=str)
        return hashlib.sha1(blob.encode()).hexdigest()[:10]

    @property
    def dirname(self) -> str:
        return f"{slug(self.label)}-seed{self.seed}-{self.key}"

    def cli_args(self, scale_config: str | list[str]) -> list[str]:
        """``fit``, the command's configs, the scale overlay(s), the command's flags, then the grid's
        values in parameter order: the W&B agent's composition (module docstring)."""
        args = ["fit"]
        for f in self.config_files if self.base_configs is None else self.base_configs:
            args += ["--config", f]
        for f in [scale_config] if isinstance(scale_config, str) else scale_config:
            args += ["--config", f]
        args += list(self.flags)
        if self.grid_args is None:
            args += [f"--{k}={format_value(v)}" for k, v in self.overrides.items()]
        else:
            args += list(self.grid_args)
        return args


@dataclass
class Sweep:
    name: str
    path: Path
    root: Path  # the repository root (paths in the sweep file are relative to it)
    config: dict[str, Any]
    paper: dict[str, Any]
    rows: list[Row]
    base_configs: list[str]
    flags: list[str]
    scale_suffix: str = ""  # "-shikra" when the command names configs/scale/paper-shikra.yaml

    @property
    def kind(self) -> str | None:
        """``paper-table`` | ``paper-figure`` | ``table`` (``KINDS``); None without a paper file."""
        return self.paper.get("kind")

    def scale_config(self, scale: str) -> list[str]:
        """The overlays of ``scale``: ``configs/scale/<scale>.yaml`` (model, trainer, DRAMA data), then,
        for a sweep on another data family, ``configs/scale/<scale>-<family>.yaml`` (its data)."""
        files = [f"configs/scale/{scale}.yaml"]
        if self.scale_suffix:
            files.append(f"configs/scale/{scale}{self.scale_suffix}.yaml")
        return files

    @property
    def columns(self) -> list[dict[str, Any]]:
        return list(self.paper.get("columns", []))

    def grid(self) -> list[dict[str, Any]]:
        """The grid's points in W&B's order (cartesian product, parameters in file order)."""
        names, choices = [], []
        for name, spec in self.config["parameters"].items():
            names.append(name)
            choices.append(spec["values"] if "values" in spec else [spec["value"]])
        return [dict(zip(names, combo)) for combo in itertools.product(*choices)]

    def row_for(self, params: dict[str, Any]) -> Row | None:
        hits = [r for r in self.rows if r.matches(params)]
        if len(hits) > 1:
            raise SweepError(
                f"{self.name}: grid point {params} matches several rows: {[r.label for r in hits]}"
            )
        return hits[0] if hits else None

    def cells(self, scale: str, seeds: list[int], only: list[str] | None = None) -> list[Cell]:
        if scale not in SCALES:
            raise SweepError(f"unknown scale {scale!r} (one of {SCALES})")
        out = []
        wanted = {slug(o) for o in only} if only else None
        for params in self.grid():
            row = self.row_for(params)
            label = row.label if row else auto_label(params)
            if wanted is not None and slug(label) not in wanted and label not in (only or []):
                continue
            for seed in seeds:
                out.append(self.make_cell(params, label, scale, seed))
        return out

    def make_cell(self, params: dict[str, Any], label: str, scale: str, seed: int) -> Cell:
        config_files = list(self.base_configs)
        overrides: dict[str, Any] = {}
        contents: dict[str, Any] = {}
        pieces: list[tuple[str, Any]] = []   # ("config", file) or ("keys", [dotted keys]) in parameter order
        for name, value in params.items():
            if name == ROW_PARAM:
                rel = str(value)
                path = self.root / rel
                if is_row_file(rel):
                    if not path.is_file():
                        raise SweepError(f"{self.name}: row file {rel} does not exist")
                    row = load_row_file(path)
                    overrides.update(row)
                    pieces.append(("keys", list(row)))
                else:
                    # a config of another package (configs/base/*.yaml): a missing one fails in
                    # the CLI, where the error is recorded with the cell
                    config_files.append(rel)
                    pieces.append(("config", rel))
                contents[rel] = hashlib.sha1(path.read_bytes()).hexdigest() if path.is_file() else "missing"
            else:
                overrides[name] = value
                pieces.append(("keys", [name]))
        overrides = self.scale_values(overrides, scale)
        grid_args: list[str] = []
        for kind, what in pieces:
            if kind == "config":
                grid_args += ["--config", what]
            else:
                grid_args += [f"--{k}={format_value(overrides[k])}" for k in what]
        # the files every cell composes: a cell run before one of them changed is another cell
        for rel in list(self.base_configs) + self.scale_config(scale):
            path = self.root / rel
            contents[rel] = hashlib.sha1(path.read_bytes()).hexdigest() if path.is_file() else "missing"
        fingerprint = {
            "sweep": self.name,
            "base_configs": self.base_configs,
            "config_files": config_files,
            "config_contents": contents,
            "flags": self.flags,
            "overrides": overrides,
            "scale": scale,
            "seed": seed,
        }
        if config_files != list(self.base_configs):
            # a base config now composes after the scale overlay (it used to come before): such a
            # cell is another cell than before; the cells without a base config keep their keys
            fingerprint["composition"] = "scale, then the grid's values (W&B's ${args})"
        return Cell(
            self.name,
            dict(params),
            label,
            scale,
            seed,
            config_files,
            overrides,
            list(self.flags),
            fingerprint,
            grid_args,
            list(self.base_configs),
        )

    def agent_args(self, params: dict[str, Any], scale: str | None = None) -> list[str]:
        """What a W&B agent runs for the grid point ``params`` (from ``fit`` on): the sweep's
        ``command`` with ``${args}`` replaced by ``--<name>=<value>`` per parameter in file order, and
        the command's scale overlay by ``scale``'s (W&B itself runs the file's own, the paper's)."""
        words = [str(w) for w in self.config["command"]]
        words = words[words.index("fit"):]
        out: list[str] = []
        replaced = False
        i = 0
        while i < len(words):
            w = words[i]
            overlay = None
            if w == "--config" and i + 1 < len(words) and _SCALE_RE.search(words[i + 1]):
                overlay, i = words[i + 1], i + 1
            elif w.startswith("--config=") and _SCALE_RE.search(w):
                overlay = w.split("=", 1)[1]
            if w == "${args}":
                out += [f"--{k}={format_value(v)}" for k, v in params.items()]
            elif overlay is not None and scale:
                if not replaced:   # the command's overlays -> the scale's (model etc., then data family)
                    for f in self.scale_config(scale):
                        out += ["--config", f]
                    replaced = True
            elif overlay is not None:
                out += ["--config", overlay]
            else:
                out.append(w)
            i += 1
        return out

    def scale_values(self, overrides: dict[str, Any], scale: str) -> dict[str, Any]:
        """Replace paper-scale values by the scale's (``scale_values`` of the paper file)."""
        table = (self.paper.get("scale_values") or {}).get(scale) or {}
        out = dict(overrides)
        for key, mapping in table.items():
            if key in out:
                for paper_value, scaled in mapping.items():
                    if isinstance(paper_value, str) and paper_value[:1] in ("{", "["):
                        paper_value = yaml.safe_load(paper_value)   # a mapping / list value, written as a key
                    if _same(out[key], paper_value):
                        out[key] = scaled
                        break
        return out


def load_sweep(path: str | Path, root: str | Path | None = None) -> Sweep:
    path = Path(path)
    root = Path(root) if root else find_root(path)
    config = yaml.safe_load(path.read_text())
    problems = structural_violations(config)
    if problems:
        raise SweepError(f"{path}: " + "; ".join(problems))
    name = path.name[: -len(".yaml")] if path.name.endswith(".yaml") else path.stem
    paper_path = paper_file(path)
    paper = yaml.safe_load(paper_path.read_text()) if paper_path.is_file() else {}
    if paper_path.is_file():
        paper_kind(paper, paper_path)
    rows = [
        Row(
            label=str(r["label"]),
            cell=r.get("cell"),
            paper=dict(r.get("paper") or {}),
            run=bool(r.get("run", True)) and r.get("cell") is not None,
            group=r.get("group"),
            note=r.get("note"),
            x=r.get("x"),
            series=r.get("series"),
            delta=r.get("delta"),
            compose=r.get("compose"),
            typo=r.get("typo"),
            inconsistent=list(r.get("inconsistent") or []),
        )
        for r in paper.get("rows", [])
    ]
    labels = {r.label for r in rows}
    check_composed(rows, paper_path)
    for i, f in enumerate(paper.get("findings") or []):
        missing = [k for k in ("claim", "better", "worse", "metrics") if k not in f]
        unknown = [f[k] for k in ("better", "worse") if k in f and f[k] not in labels]
        if missing or unknown or not isinstance(f.get("metrics"), list):
            raise SweepError(f"{paper_path}: finding {i + 1} ({f.get('claim', '?')!r}): "
                             + (f"missing {missing}; " if missing else "")
                             + (f"rows {unknown} are not rows of the table; " if unknown else "")
                             + "expected claim, better, worse (row labels) and metrics (a list)")
    base_configs, flags = parse_command(config["command"])
    return Sweep(name, path, root, config, paper, rows, base_configs, flags, scale_suffix(config["command"]))


COMPOSE_PARTS = ("captions", "boxes")


def check_composed(rows: list[Row], paper_path: Path) -> None:
    """A ``compose`` row names, for each of ``captions`` and ``boxes``, another row that is run (a
    cell of the grid), and has no cell of its own; else a ``SweepError`` naming the file and the row."""
    by_label = {r.label: r for r in rows}
    for r in rows:
        if r.compose is None:
            continue
        where = f"{paper_path}: row {r.label!r}"
        if not isinstance(r.compose, dict) or set(r.compose) != set(COMPOSE_PARTS):
            raise SweepError(f"{where}: compose must be a mapping with exactly {list(COMPOSE_PARTS)} "
                             f"(the row whose captions, the row whose boxes), got {r.compose!r}")
        if r.cell is not None or r.delta:
            raise SweepError(f"{where}: a compose row is not run itself: it has no cell (and no delta)")
        for part in COMPOSE_PARTS:
            src = by_label.get(str(r.compose[part]))
            if src is None:
                raise SweepError(f"{where}: compose {part}: {r.compose[part]!r} is not a row of the table")
            if not src.run or src.compose or src.delta:
                raise SweepError(f"{where}: compose {part}: row {src.label!r} is not run (a compose row "
                                 "takes the metrics of rows that are cells of the grid)")
        if r.compose["captions"] == r.compose["boxes"]:
            raise SweepError(f"{where}: compose names one row for both captions and boxes")


def scale_suffix(command: list) -> str:
    """The data-family suffix of the command's scale overlay (``paper-shikra.yaml`` -> ``-shikra``)."""
    for w in (str(w).split("=", 1)[-1] for w in command):
        m = re.search(r"(?:^|/)configs/scale/[^/-]+(-[^/]+)?\.ya?ml$", w)
        if m:
            return m.group(1) or ""
    return ""


def parse_command(command: list) -> tuple[list[str], list[str]]:
    """Base configs (scale overlay removed) and other flags of ``hilmd.cli fit ... ${args}``."""
    words = [str(w) for w in command]
    try:
        start = words.index("fit") + 1
    except ValueError as err:
        raise SweepError("command has no `fit`") from err
    words = [w for w in words[start:] if w != "${args}"]
    configs, flags = [], []
    i = 0
    while i < len(words):
        w = words[i]
        if w == "--config":
            if i + 1 >= len(words):
                raise SweepError("--config without a file in command")
            value = words[i + 1]
            i += 2
        elif w.startswith("--config="):
            value = w.split("=", 1)[1]
            i += 1
        else:
            flags.append(w)
            i += 1
            continue
        if not _SCALE_RE.search(value):
            configs.append(value)
    return configs, flags


def paper_kind(paper: Any, paper_path: Path) -> str:
    """The ``kind`` a paper file declares; a ``SweepError`` naming the file when it is missing or not
    one of ``KINDS``."""
    kind = paper.get("kind") if isinstance(paper, dict) else None
    if kind not in KINDS:
        raise SweepError(f"{paper_path}: kind must be one of {', '.join(KINDS)} (what the file shows: a "
                         f"table of the paper, a figure of the paper, a table of the project's own), got {kind!r}")
    return kind


def sweep_kinds(directory: str | Path) -> dict[str, str]:
    """Sweep name -> the ``kind`` its paper file declares, for every sweep file of ``directory`` that
    has a paper file (``make help``, the tests and the report find the tables this way)."""
    out = {}
    for path in sweep_files(directory):
        paper_path = paper_file(path)
        if paper_path.is_file():
            out[path.name[: -len(".yaml")]] = paper_kind(yaml.safe_load(paper_path.read_text()), paper_path)
    return out


def make_target(name: str, directory: str | Path) -> str:
    """The make target of sweep ``name`` of ``directory`` (``table-<name>`` without a paper file)."""
    paper_path = Path(directory) / f"{name}.paper.yaml"
    if not paper_path.is_file():
        return f"table-{name}"
    return f"{KINDS[paper_kind(yaml.safe_load(paper_path.read_text()), paper_path)]}-{name}"


def paper_file(sweep_path: Path) -> Path:
    return sweep_path.with_name(sweep_path.name.replace(".yaml", ".paper.yaml"))


def sweep_files(directory: str | Path) -> list[Path]:
    """The sweep files of ``directory`` (paper files and row files excluded)."""
    return sorted(p for p in Path(directory).glob("*.yaml") if not p.name.endswith(".paper.yaml"))


def is_row_file(rel: str) -> bool:
    return Path(rel).parts[:1] == ("sweeps",)


def load_row_file(path: Path) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise SweepError(f"row file {path} is not a mapping")
    for k in data:
        if "." not in str(k):
            raise SweepError(f"row file {path}: key {k!r} is not a dotted key")
    return dict(data)


def find_root(start: Path) -> Path:
    for p in [start.resolve().parent, *start.resolve().parents]:
        if (p / "pyproject.toml").is_file() and (p / "sweeps").is_dir():
            return p
    return Path.cwd()


# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------
def format_value(v: Any) -> str:
    """A value as jsonargparse reads it back on the command line."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9]+", "-", str(text)).strip("-").lower()
    return s or "row"


def auto_label(params: dict[str, Any]) -> str:
    parts = []
    for k, v in params.items():
        short = Path(str(v)).stem if k == ROW_PARAM else v
        parts.append(f"{k.rsplit('.', 1)[-1]}={short}")
    return ",".join(parts)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or (isinstance(a, bool) and isinstance(b, bool) and a == b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return a == b or str(a) == str(b)
