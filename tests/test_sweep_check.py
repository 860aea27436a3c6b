"""`python -m hilmd.sweep check`: every cell resolved and built on meta; broken rows are named."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from hilmd.sweeps import check as chk
from hilmd.sweeps.spec import load_sweep, sweep_files

ROOT = Path(__file__).resolve().parents[1]


# -- the paper-shape build without weights ----------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    from hilmd.profiling.meta import build_meta, example_batch, without_weights

    config = chk.resolve(
        [
            "fit",
            "--config",
            "configs/hilmd.yaml",
            "--config",
            "configs/data/drama.yaml",
            "--config",
            "configs/scale/paper.yaml",
        ],
        ROOT,
    )
    args, rewrites = without_weights(config["model"]["init_args"])
    model = build_meta(args, rewrite=False)
    return model, rewrites, example_batch(model, 1)


def test_paper_model_has_the_releases_shapes(paper):
    model, rewrites, _ = paper
    assert {r.key: r.architecture for r in rewrites} == {
        "model.init_args.vision.pretrained": "EVA-CLIP ViT-g/14",
        "model.init_args.projection.pretrained": "BLIP-2 Q-Former",
        "model.init_args.projection.instruct_pretrained": "InstructBLIP Q-Former",   # (the other bases' rows)
        "model.init_args.projection.video_pretrained": "Video-LLaMA video Q-Former",
        "model.init_args.llm.pretrained": "Vicuna-7B",
    }
    assert all(p.is_meta for p in model.parameters())
    counts = model.parameter_counts()
    # Vicuna-7B: 32 x (4 D^2 + 3 D F + 2 D) + 2 V D + D (untied embedding and head, final norm)
    D, F, V = 4096, 11008, 32000
    assert counts["llm"]["total"] == 32 * (4 * D * D + 3 * D * F + 2 * D) + 2 * V * D + D
    # EVA-CLIP ViT-g/14 with 39 blocks, BLIP-2's Q-Former (12 layers, cross-attention every other)
    assert counts["vision"]["total"] == 985_952_256 and counts["vision"]["trainable"] == 0
    assert model.projection.qformer.config.num_hidden_layers == 12
    assert model.projection.qformer.config.encoder_hidden_size == 1408
    # the pretrained Q-Former stays frozen after its path is rewritten (frozen: null = frozen iff pretrained)
    assert not any(p.requires_grad for p in model.projection.qformer.parameters())
    # the stand-in tokenizer has the real size: the <image> token lands after Vicuna's 32000
    assert model.llm.base_vocab == 32000 and len(model.text_processor.tokenizer) == 32001


def test_paper_forward_on_meta(paper):
    model, _, batch = paper
    assert tuple(batch["video"].shape) == (1, 5, 3, 224, 224) and tuple(batch["hr"].shape) == (
        1,
        1,
        3,
        1000,
        1000,
    )
    losses, _ = model(batch)
    assert losses["loss"].is_meta and losses["loss"].shape == ()


def test_unknown_and_stale_weights_are_named():
    from hilmd.profiling.meta import UnknownWeights, without_weights

    with pytest.raises(UnknownWeights, match=r"model.init_args.llm.pretrained: .*HILMD_NOPE_PATH"):
        without_weights({"llm": {"pretrained": "${HILMD_NOPE_PATH}"}})
    with pytest.raises(UnknownWeights, match="tiny-v0/resnet50.*artifacts/tiny-v3"):
        without_weights({"spatial": {"encoder": "resnet50", "pretrained": "artifacts/tiny-v0/resnet50"}})
    with pytest.raises(UnknownWeights, match="ResNet-50 weights for spatial.encoder 'vit_b'"):
        without_weights({"spatial": {"encoder": "vit_b", "pretrained": "${HILMD_RESNET50_PATH}"}})
    # a missing stage-0 folder of the current recipe: the recipe's architecture
    args, rw = without_weights({"llm": {"pretrained": str(Path("/nonexistent/artifacts/tiny-v3/llm"))}})
    assert args["llm"]["config"]["hidden_size"] == 256 and args["llm"]["pretrained"] is None
    assert rw[0].architecture == "stage-0 llm (recipe: not built yet)"


# -- the check over the repository's sweeps ---------------------------------------------------------
@pytest.mark.parametrize("scale", ["smoke", "paper"])
def test_every_sweep_passes_the_check(scale, capsys):
    start = time.monotonic()
    rc = chk.check_files(sweep_files(ROOT / "sweeps"), scale)
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if " | " in line]
    assert rc == 0, "\n".join(line for line in lines if "ERROR" in line)
    n_cells = sum(len(load_sweep(p).cells(scale, [0])) for p in sweep_files(ROOT / "sweeps"))
    assert len(lines) == n_cells > 50
    print(f"[time] check of {n_cells} cells at {scale}: {time.monotonic() - start:.0f}s")
    if scale == "paper":
        # the full model at batch 8 per GPU: 7.8B frozen (ViT-g, Q-Former, Vicuna-7B), tens of M trainable
        ours = next(line for line in lines if line.startswith("[check] sota | Ours |"))
        assert "frozen 7829.5M" in ours and " OK" in ours


def _repo_with(tmp_path: Path, rows: dict[str, str]) -> Path:
    """A repository copy (configs only) with a sweep whose rows are ``rows`` (row file -> body)."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "configs", root / "configs")
    (root / "pyproject.toml").write_text("")
    (root / "sweeps" / "rows").mkdir(parents=True)
    for name, body in rows.items():
        (root / "sweeps" / "rows" / name).write_text(body)
    values = "\n".join(f"      - sweeps/rows/{n}" for n in rows)
    (root / "sweeps" / "broken.yaml").write_text(f"""name: broken
method: grid
parameters:
  config:
    values:
{values}
command: ["${{env}}", python, -m, hilmd.cli, fit, --config, configs/hilmd.yaml, --config, configs/data/drama.yaml,
          --config, configs/scale/paper.yaml, --test_after_fit=true, "${{args}}"]
""")
    return root


def test_a_broken_row_fails_the_check(tmp_path, capsys):
    root = _repo_with(
        tmp_path,
        {
            "good.yaml": "model.init_args.spatial.num_p_adapters: 2\n",
            "decoder.yaml": "model.init_args.llm.kind: text_decoder\n",  # beside the inherited llm.pretrained
            "typo.yaml": "model.init_args.spatial.num_p_adaptors: 2\n",  # no such setting
            "frames.yaml": "data.init_args.video_size: 336\n",  # the ViT takes 224^2
        },
    )
    rc = chk.check_files([root / "sweeps" / "broken.yaml"], "paper")
    out = capsys.readouterr().out
    assert rc == 1
    line = {
        name: next(x for x in out.splitlines() if f"| {name} |" in x)
        for name in ("config=good", "config=decoder", "config=typo", "config=frames")
    }
    assert line["config=good"].endswith("| OK")
    assert (
        "ERROR (model.init_args.llm" in line["config=decoder"]
        and "llm.pretrained must be null" in line["config=decoder"]
    )
    assert "ERROR" in line["config=typo"] and "num_p_adaptors" in line["config=typo"]
    assert (
        "ERROR (data.init_args / model.init_args.vision)" in line["config=frames"]
        and "224" in line["config=frames"]
    )
    assert "3 failed" in out


def test_the_runner_stops_before_the_first_cell(tmp_path):
    from hilmd.sweeps.runner import run_sweep
    from hilmd.sweeps.spec import SweepError

    root = _repo_with(tmp_path, {"decoder.yaml": "model.init_args.llm.kind: text_decoder\n"})
    sweep = load_sweep(root / "sweeps" / "broken.yaml", root)
    with pytest.raises(SweepError, match="preflight.*config=decoder"):
        run_sweep(sweep, "paper", [0], tmp_path / "out", artifacts=False, log=lambda *_: None)
    assert not (tmp_path / "out" / "broken").exists()


def test_memory_grows_with_the_batch():
    """The estimate at the scale's per-device batch: activations scale with it, weights do not."""
    config = chk.resolve(
        [
            "fit",
            "--config",
            "configs/hilmd.yaml",
            "--config",
            "configs/data/drama.yaml",
            "--config",
            "configs/scale/smoke.yaml",
        ],
        ROOT,
    )
    one = chk.check_config(
        {**config, "data": {"init_args": {**config["data"]["init_args"], "batch_size": 1}}}
    )
    four = chk.check_config(
        {**config, "data": {"init_args": {**config["data"]["init_args"], "batch_size": 4}}}
    )
    assert one.ok and four.ok and one.trainable == four.trainable > 0
    assert four.memory_gb > one.memory_gb


@pytest.mark.parametrize("scale", ["smoke", "tiny"])
def test_backbone_rows_are_four_models_and_pretrained_is_the_scratch_shape(scale):
    """Table HRES at the small scales: ResNet-101 deeper than ResNet-50, ViT-L bigger than ViT-B
    (the overlay once gave both ResNets depths [1, 1, 1, 1]; the scratch ViTs were the releases'
    86M / 303M), and each pretrained row the shape of its scratch row (stage 0's substitute)."""
    sweep = load_sweep(ROOT / "sweeps" / "ablation-backbone.yaml")
    got = {r.label: r for r in chk.check_sweep(sweep, scale, log=lambda *_: None)}
    assert all(r.ok for r in got.values()), {k: r.error for k, r in got.items() if not r.ok}
    n = {k: r.trainable for k, r in got.items()}
    assert n["ResNet50"] < n["ResNet101"] < n["ViT-L"] and n["ViT-B"] < n["ViT-L"]
    for name in ("ResNet50", "ResNet101", "ViT-B", "ViT-L"):
        assert n[f"{name} pretrained"] == n[name]


class _PluginBackbone(__import__("torch").nn.Module):
    """A backbone registered from outside the package (a plug-in): one strided conv per scale."""

    def __init__(self, width: int = 8):
        super().__init__()
        from torch import nn

        self.convs = nn.ModuleList(nn.Conv2d(3, width, s, s) for s in (8, 16, 32))
        self.channels = (width,) * 3

    def forward(self, x):
        return [c(x) for c in self.convs]


@pytest.fixture
def plugin_backbone(monkeypatch):
    from hilmd.model.hrs_encoder import BACKBONES, BackboneSpec
    from hilmd.model.registry import config_keys

    spec = BackboneSpec(lambda config, pretrained: _PluginBackbone(**config), config_keys("PluginNet", ("width",)),
                        pretrained=False)
    monkeypatch.setitem(BACKBONES._entries, "plugin_net", spec)
    return "plugin_net"


def test_a_plugin_backbone_is_checked_by_its_spec(plugin_backbone, tmp_path, capsys):
    """A backbone registered after import is accepted by the preflight, and a misspelt key of its
    config is refused with the keys its spec accepts (the check reads the spec, no list of names)."""
    bad = chk.unknown_config_keys({"spatial": {"encoder": plugin_backbone, "config": {"widht": 8}}})
    assert bad == [("model.init_args.spatial.config", ["widht"], "PluginNet (spatial.encoder plugin_net)")]
    assert chk.unknown_config_keys({"spatial": {"encoder": plugin_backbone, "config": {"width": 8}}}) == []
    root = _repo_with(tmp_path, {
        "plugin.yaml": f"model.init_args.spatial.encoder: {plugin_backbone}\nmodel.init_args.spatial.config: {{width: 8}}\n",
        "typo.yaml": f"model.init_args.spatial.encoder: {plugin_backbone}\nmodel.init_args.spatial.config: {{widht: 8}}\n",
        "nosuch.yaml": "model.init_args.spatial.encoder: plugin_nett\n",
    })
    rc = chk.check_files([root / "sweeps" / "broken.yaml"], "paper")
    out = capsys.readouterr().out
    line = {n: next(x for x in out.splitlines() if f"| {n} |" in x) for n in ("config=plugin", "config=typo",
                                                                             "config=nosuch")}
    assert rc == 1 and line["config=plugin"].endswith("| OK"), out[-3000:]
    assert "ERROR (model.init_args.spatial.config)" in line["config=typo"] and "widht" in line["config=typo"]
    assert "ERROR" in line["config=nosuch"] and "plugin_net" in line["config=nosuch"]   # the allowed list
