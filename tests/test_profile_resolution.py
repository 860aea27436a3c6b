"""`python -m hilmd.profile`: the real HiLMD at paper size on meta, the JSON schema, the curves, the countings."""

import json
import time

import pytest

from hilmd.profiling import resolution as prof
from hilmd.profiling.cli import main as profile_main


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("profile")
    import contextlib
    import io

    buf = io.StringIO()
    t = time.time()
    with contextlib.redirect_stdout(buf):
        assert profile_main(["--resolutions", "224", "1000", "--json", "--out", str(out)]) == 0
    return json.loads(buf.getvalue()), out, time.time() - t


@pytest.fixture(scope="module")
def baseline_224():
    model, batch = prof.build("baseline", 224)
    return model, batch, prof.count_forward_flops(model, batch, "macs")


def test_json_schema(run):
    data, out, _ = run
    assert set(data) == {"rows", "counting"} and data["counting"] == "flops"
    assert len(data["rows"]) == 4
    for row in data["rows"]:
        assert set(row) == {"model", "resolution", "flops", "train_memory_gb"}
        assert row["model"] in ("baseline", "hilmd")
        assert isinstance(row["resolution"], int)
        assert isinstance(row["flops"], float) and isinstance(row["train_memory_gb"], float)
    for name in ("resolution_cost.md", "resolution_cost.csv", "resolution_cost.png"):
        assert (out / name).stat().st_size > 0


def test_curves(run):
    data, _, seconds = run
    f = {(r["model"], r["resolution"]): r["flops"] for r in data["rows"]}
    m = {(r["model"], r["resolution"]): r["train_memory_gb"] for r in data["rows"]}
    # the baseline's ViT sees (R // 14)^2 patches per frame: FLOPs grow at least with the token count
    tokens = {224: 16**2 + 1, 1000: 71**2 + 1}
    assert f["baseline", 1000] / f["baseline", 224] > 0.6 * tokens[1000] / tokens[224]
    # HiLM-D: the video stays at 224^2, only the HR frame grows -> nearly flat
    assert f["hilmd", 224] < f["hilmd", 1000] < 1.5 * f["hilmd", 224]
    assert f["hilmd", 1000] < f["baseline", 1000] / 10
    # memory: the baseline does not fit a 32 GB V100 at 1000^2, HiLM-D does (the paper's claim)
    assert m["baseline", 224] < m["baseline", 1000]
    assert m["baseline", 1000] > 32 > m["hilmd", 1000]
    assert seconds < 120


def test_the_profile_runs_hilmd_itself(baseline_224):
    """The profiled model is ``hilmd.model.HiLMD`` from the paper configs, fed its own text processor's batch."""
    from hilmd.model import HiLMD

    model, batch, _ = baseline_224
    assert isinstance(model, HiLMD) and model.spatial_encoder is None
    assert tuple(batch["video"].shape) == (1, 5, 3, 224, 224)
    assert batch["input_ids"].is_meta and prof.llm_tokens(model, batch) > model.num_visual_tokens == 32
    assert model.vision.vit.config.num_hidden_layers == 39 and model.llm.dim == 4096


def test_llm_part_matches_closed_form(baseline_224):
    """The LLM's share at paper size equals the hand formula for Vicuna-7B (exact)."""
    model, batch, (_, parts) = baseline_224
    T = prof.llm_tokens(model, batch)
    D, F, L, V, H = 4096, 11008, 32, 32000, 32
    added = len(model.text_processor.tokenizer) - V  # <image>: one row of the extended head
    per_layer = T * (4 * D * D + 3 * D * F) + 2 * H * T * T * (D // H)
    assert parts["llm"] == L * per_layer + T * D * (V + added)


def test_countings_differ_by_what_they_leave_out(baseline_224):
    """modules = all minus the attention matmuls (and functional projections); paper = modules minus the
    ViT's qkv projection, which LAVIS's EVA-CLIP computes with F.linear: 39 blocks x tokens x 1408 x 4224."""
    model, batch, (_, parts) = baseline_224
    assert parts["count_paper"] < parts["count_modules"] < parts["count_all"]
    vit_tokens = 5 * (16 * 16 + 1)
    assert parts["count_modules"] - parts["count_paper"] == 39 * vit_tokens * 1408 * 3 * 1408


def test_macs_are_half_of_flops():
    model, batch = prof.build("hilmd", 336)
    f, _ = prof.count_forward_flops(model, batch, "flops")
    mac, _ = prof.count_forward_flops(model, batch, "macs")
    assert f == 2 * mac


def test_parameter_counts():
    c = prof.parameter_counts()
    D, r = 1408, 384
    st_one = D * r + r + r * 3 + r + r * D + D  # down, depth-wise conv (3,1,1), up
    frozen, lora = c["resnet50, LLM frozen"], c["resnet50, LLM lora"]
    assert frozen["st_adapters"] == 39 * st_one
    assert lora["all"] - frozen["all"] == lora["lora"] == 32 * 16 * 2 * (4096 + 4096)   # r = 16 on q, v (docs/paper_scale.md)
    assert frozen["vision"] == frozen["llm"] == 0
    assert (
        900e6 < c["frozen parts (total)"]["vision"] < 1.1e9 and 6.5e9 < c["frozen parts (total)"]["llm"] < 7e9
    )
    # the paper's CNN (the config's) is smaller than ResNet-50
    assert c["hrs_resnet, LLM frozen"]["hrs_encoder"] < frozen["hrs_encoder"]
