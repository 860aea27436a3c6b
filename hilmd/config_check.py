"""Settings checked before anything is built: the CLI runs ``check_config`` on the resolved config
before it creates the run directory, the data module or the model, and refuses a bad value naming
its key.

* the model's settings groups (``hilmd.model.settings``; their ``__post_init__`` holds the ranges:
  learning rates > 0 and finite, ``loss.lambda_det`` >= 0, ...);
* the data module's sizes: ``batch_size`` / ``eval_batch_size`` >= 1, ``video_size`` / ``hr_size`` /
  ``num_frames`` / ``num_hr_frames`` >= 1;
* the sizes against the towers: ``video_size`` is the size the ViT runs at (``vision.input_size``, or
  its own ``image_size``); ``hr_size`` a multiple of a ViT HRS backbone's patch (``vit_b`` / ``vit_l``
  would drop the rest of the frame without a word);
* every local weights path a setting names exists: ``no such folder: PATH (key)`` in one line, not a
  hub repo-id error (nothing is fetched from a hub).
"""

from __future__ import annotations

import json
from pathlib import Path

from hilmd.ranges import ConfigError, _number, check_range  # noqa: F401 (importable here as before)


def _plain(value):
    """jsonargparse Namespaces -> dicts (recursively); anything else as is."""
    if hasattr(value, "as_dict"):
        return value.as_dict()
    return value


def _projection_reads(groups: dict) -> tuple[str, ...]:
    """The path settings the chosen ``projection.type`` reads (its spec's ``reads``, as ``build_model``)."""
    from hilmd.model.projection import PROJECTIONS

    kind = groups["projection"].get("type", "linear")
    return PROJECTIONS.get(kind).reads if kind in PROJECTIONS else ()


# the model's weights paths: (group, field, read when) -- a path a setting does not read is not checked
_WEIGHT_PATHS = (
    ("vision", "pretrained", lambda s: True),
    ("spatial", "pretrained", lambda s: s["spatial"].get("enabled", True)),
    ("projection", "pretrained", lambda s: "pretrained" in _projection_reads(s)),
    ("projection", "proj_pretrained", lambda s: "proj_pretrained" in _projection_reads(s)),
    ("projection", "instruct_pretrained", lambda s: s["projection"].get("instruction_aware", False)),
    ("projection", "video_pretrained", lambda s: "video_pretrained" in _projection_reads(s)),
    ("llm", "pretrained", lambda s: True),
    ("llm", "tokenizer", lambda s: True),
)
_DATA_SIZES = {"batch_size": False, "eval_batch_size": True, "video_size": False, "hr_size": False,
               "num_frames": False, "num_hr_frames": False}


def check_model_settings(init_args: dict, prefix: str = "model.init_args.") -> dict:
    """Each settings group of ``HiLMD`` built from ``init_args`` (its ranges checked) -> the groups."""
    from dataclasses import asdict

    from hilmd.model import settings as S

    groups = {"vision": S.VisionSettings, "spatial": S.SpatialSettings, "projection": S.ProjectionSettings,
              "llm": S.LLMSettings, "detector": S.DetectorSettings, "loss": S.LossSettings,
              "optim": S.OptimSettings, "generation": S.GenerationSettings, "prompt": S.PromptSettings,
              "evaluation": S.EvaluationSettings}
    out = {}
    for name, cls in groups.items():
        value = _plain(init_args.get(name))
        if value is None:
            value = {}
        elif not isinstance(value, dict):
            value = asdict(value)
        try:
            out[name] = asdict(cls(**value))
        except ValueError as e:
            raise ConfigError(f"{prefix}{e}") from None
    return out


def check_weight_paths(groups: dict, prefix: str = "model.init_args.") -> None:
    from hilmd.model.paths import local_path

    for group, name, read in _WEIGHT_PATHS:
        raw = groups[group].get(name)
        if not raw or raw == "None" or not read(groups):
            continue
        key = f"{prefix}{group}.{name}"
        try:
            path = local_path(raw)
        except ValueError as e:
            raise ConfigError(f"{e} ({key})") from None
        if not Path(path).exists():
            raise ConfigError(f"no such folder: {path} ({key})")


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _geometry(config: dict | None, pretrained: str | None, defaults) -> tuple[int | None, int | None]:
    """(image_size, patch_size) of a ViT from its config dict, its folder's config.json or the
    config class's defaults (``defaults()``, an instance); None where unknown."""
    from hilmd.model.paths import local_path

    if pretrained:
        try:
            cfg = _json(Path(local_path(pretrained)) / "config.json")
        except ValueError:
            cfg = {}
        cfg = cfg.get("vision_config", cfg)
    else:
        cfg = dict(config or {})
    base = defaults() if defaults is not None else None
    image = cfg.get("image_size", getattr(base, "image_size", None))
    patch = cfg.get("patch_size", getattr(base, "patch_size", None))
    image = image[0] if isinstance(image, (list, tuple)) else image
    patch = patch[0] if isinstance(patch, (list, tuple)) else patch
    return image, patch


def _config_defaults(reader):
    """An instance of the transformers config class a spec's ``config`` reader names (None for a
    reader of plain keys, or none): the defaults of a tower / backbone built from a partial dict."""
    if reader is None or reader.keys is not None:
        return None
    return reader.load()()


def _vision_defaults(kind: str):
    from hilmd.model.vision import VISION_TOWERS

    return _config_defaults(VISION_TOWERS.get(kind).config) if kind in VISION_TOWERS else None


def check_sizes(groups: dict, data: dict, model_prefix: str = "model.init_args.",
                data_prefix: str = "data.init_args.") -> None:
    """The data's frame sizes against the towers that read them (see the module docstring)."""
    v, s = groups["vision"], groups["spatial"]
    video_size = data.get("video_size")
    if video_size is not None:
        kind = v.get("kind", "clip")
        image, _ = _geometry(v.get("config"), v.get("pretrained"), lambda: _vision_defaults(kind))
        runs_at = v.get("input_size") if v.get("input_size") not in (None, "None") else image
        if runs_at is not None and int(video_size) != int(runs_at):
            which = f"{model_prefix}vision.input_size" if v.get("input_size") not in (None, "None") \
                else f"the ViT's image_size ({model_prefix}vision.config / pretrained)"
            raise ConfigError(
                f"{data_prefix}video_size={video_size} but the ViT runs at {runs_at}^2 ({which}); set "
                f"{model_prefix}vision.input_size={video_size} to run it at the data's size "
                f"(position embeddings interpolated), or the data's video_size to {runs_at}")
    hr_size = data.get("hr_size")
    encoder = s.get("encoder", "hrs_resnet")
    if hr_size is not None and s.get("enabled", True):
        # a backbone whose config has a patch (a ViT's) drops the pixels past the last whole patch
        from hilmd.model.hrs_encoder import BACKBONES

        reader = BACKBONES.get(encoder).config if encoder in BACKBONES else None
        _, patch = _geometry(s.get("config"), s.get("pretrained"), lambda: _config_defaults(reader))
        if patch and int(hr_size) % int(patch):
            raise ConfigError(
                f"{data_prefix}hr_size={hr_size} is not a multiple of the HRS encoder's patch {patch} "
                f"({model_prefix}spatial.encoder={encoder}): its last {int(hr_size) % int(patch)} pixel "
                f"rows and columns would be dropped; use a multiple of {patch}")


def check_data_settings(data: dict, prefix: str = "data.init_args.") -> None:
    for key, optional in _DATA_SIZES.items():
        if key in data:
            check_range(f"{prefix}{key}", data[key], 1, optional=optional)
            if data[key] not in (None, "None") and int(data[key]) != data[key]:
                raise ConfigError(f"{prefix}{key} must be an integer, got {data[key]!r}")
    if "num_workers" in data:
        check_range(f"{prefix}num_workers", data["num_workers"], 0)


CONFIG_SUFFIXES = (".yaml", ".yml", ".json")


def check_config_files(argv: list[str]) -> None:
    """Every config file named on the command line (``--config F``, ``--trainer F``, ``--data=F``)
    is UTF-8 YAML: a failure names the file and the line, before jsonargparse reads it (whose own
    error would be a bare ``UnicodeDecodeError``)."""
    import yaml

    from hilmd.jsonio import read_text

    for arg in argv:
        value = arg.split("=", 1)[1] if arg.startswith("--") and "=" in arg else arg
        if not value.endswith(CONFIG_SUFFIXES) or not Path(value).is_file():
            continue
        text = read_text(value, "config file", ConfigError)
        try:
            yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            at = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
            raise ConfigError(f"{value}: malformed YAML{at}: {getattr(e, 'problem', None) or e}") from None


def check_config(cfg) -> None:
    """The CLI's check of a resolved config (a jsonargparse Namespace or dict with ``model`` and
    ``data`` as ``{class_path, init_args}``); raises ``ConfigError`` naming the key."""
    cfg = _plain(cfg)
    model = _plain(cfg.get("model")) or {}
    data = _plain(cfg.get("data")) or {}
    data_args = dict(_plain(data.get("init_args")) or {}) if isinstance(data, dict) else {}
    check_data_settings(data_args)
    if not isinstance(model, dict) or not str(model.get("class_path", "")).startswith("hilmd.model"):
        return
    groups = check_model_settings(dict(_plain(model.get("init_args")) or {}))
    check_weight_paths(groups)
    check_sizes(groups, data_args)
