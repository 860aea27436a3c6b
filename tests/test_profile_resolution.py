"""`python -m hilmd.profile`: paper-size models on meta, the JSON schema, the shape of the curves."""

import json
import time

import pytest

from hilmd import profile as prof


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("profile")
    import contextlib
    import io

    buf = io.StringIO()
    t = time.time()
    with contextlib.redirect_stdout(buf):
        assert prof.main(["--resolutions", "224", "448", "1000", "--json", "--out", str(out)]) == 0
    return json.loads(buf.getvalue()), out, time.time() - t


def test_json_schema(run):
    data, out, _ = run
    assert set(data) == {"rows", "counting"} and data["counting"] == "flops"
    assert len(data["rows"]) == 6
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
    tokens = {224: 16**2 + 1, 448: 32**2 + 1, 1000: 71**2 + 1}
    assert f["baseline", 224] < f["baseline", 448] < f["baseline", 1000]
    assert f["baseline", 1000] / f["baseline", 224] > 0.6 * tokens[1000] / tokens[224]
    # HiLM-D: the video stays at 224^2, only the HR frame grows -> nearly flat
    assert f["hilmd", 224] < f["hilmd", 1000] < 1.5 * f["hilmd", 224]
    assert f["hilmd", 1000] < f["baseline", 1000] / 10
    # memory: the baseline does not fit a 32 GB V100 at 1000^2, HiLM-D does (the paper's claim)
    assert m["baseline", 224] < m["baseline", 448] < m["baseline", 1000]
    assert m["baseline", 1000] > 32 > m["hilmd", 1000]
    assert seconds < 60


def test_llm_part_matches_closed_form():
    """The LLM's share at paper size equals the hand formula for Vicuna-7B (exact)."""
    size = prof.PaperSize()
    model = prof.build("baseline", 224, size)
    _, parts = prof.count_forward_flops(model, "macs")
    T = size.num_query_tokens + size.text_tokens
    D, F, L, V, H = 4096, 11008, 32, 32000, 32
    per_layer = T * (4 * D * D + 3 * D * F) + 2 * H * T * T * (D // H)
    assert parts["llm"] == L * per_layer + T * D * V


def test_macs_are_half_of_flops():
    model = prof.build("hilmd", 336)
    f, _ = prof.count_forward_flops(model, "flops")
    mac, _ = prof.count_forward_flops(model, "macs")
    assert f == 2 * mac


def test_parameter_counts():
    c = prof.parameter_counts()
    size = prof.PaperSize()
    D, r = size.vit["hidden_size"], size.st_adapter_dim
    st_one = D * r + r + r * 3 + r + r * D + D  # down, depth-wise conv (3,1,1), up
    frozen, lora = c["resnet50, LLM frozen"], c["resnet50, LLM lora"]
    assert frozen["st_adapters"] == size.vit["num_hidden_layers"] * st_one
    assert lora["all"] - frozen["all"] == lora["lora"] == 32 * 8 * 2 * (4096 + 4096)
    assert frozen["vision"] == frozen["llm"] == 0
    assert (
        900e6 < c["frozen parts (total)"]["vision"] < 1.1e9 and 6.5e9 < c["frozen parts (total)"]["llm"] < 7e9
    )
    # the profile's trainable set is the model's own declaration
    profiled = prof.build("hilmd", 224, size)
    assert sum(p.numel() for p in profiled.parameters() if p.requires_grad) == frozen["all"]
