"""A cell's config as ``hilmd.cli`` would run it, resolved by the CLI's own LightningCLI parser in
process without instantiating anything (``resolve``); a bad config is a ``ConfigError`` naming the
key when the parser's message names one. The sweep preflight (``hilmd.sweeps.check``) and
``python -m hilmd.profile`` (``hilmd.profiling.resolution``) resolve through it."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

GROUPS = (
    "vision",
    "spatial",
    "projection",
    "llm",
    "detector",
    "loss",
    "optim",
    "generation",
    "prompt",
    "evaluation",
)


class ConfigError(ValueError):
    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key


# -- resolving a cell's config ------------------------------------------------------------------------
_RESOLVERS: dict = {}


def _resolver():
    """One LightningCLI of ``hilmd.cli`` that parses and instantiates nothing, kept for the process:
    building its parser takes as long as parsing a config, so every cell reuses it."""
    if "cli" not in _RESOLVERS:
        from hilmd.cli import HiLMDCLI

        class _Resolve(HiLMDCLI):
            def parse_arguments(self, parser, args):
                self.config = {"subcommand": None}  # the parser only: each cell is parsed by ``resolve``

            def _parse_ckpt_path(self):
                pass

            def _set_seed(self):
                pass

            def before_instantiate_classes(self):
                pass

            def instantiate_classes(self):
                pass

            def after_instantiate_classes(self):
                pass

            def _run_subcommand(self, subcommand):
                pass

        _RESOLVERS["cli"] = _Resolve(args=[], run=True)
    return _RESOLVERS["cli"]


def resolve(args: list[str], root: str | Path) -> dict[str, Any]:
    """The config ``hilmd.cli <args>`` would run with (``args`` starts with the subcommand), parsed
    by the CLI's own parser (relative paths from ``root``); nothing is instantiated or written."""
    cli = _resolver()
    err = io.StringIO()
    with contextlib.chdir(root), contextlib.redirect_stderr(err):
        try:
            config = cli.parser.parse_args(list(args))
        except SystemExit as exc:  # jsonargparse reports a bad config on stderr and exits
            text = err.getvalue()
            text = text[text.find("error:") :] if "error:" in text else text
            message = " ".join(line.strip() for line in text.strip().splitlines()[:8])
            raise ConfigError(message or f"the CLI parser exited with {exc.code}", _key_in(message)) from None
    sub = config.get("subcommand")
    return (config[sub] if sub else config).as_dict()


def _key_in(message: str) -> str | None:
    """The dotted config key a parser message names, if any."""
    import re

    m = re.search(r"\b(?:(?:model|data)\.init_args|trainer)(?:\.[A-Za-z_][A-Za-z0-9_]*)+", message or "")
    if m:
        return m.group(0)
    m = re.search(rf"\b({'|'.join(GROUPS)})\.([a-z_]+)\b", message or "")  # the model's own messages
    return f"model.init_args.{m.group(1)}.{m.group(2)}" if m else None
