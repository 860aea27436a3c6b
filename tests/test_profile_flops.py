"""The FLOP counter against counts worked out by hand (exact equality)."""

import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch._subclasses.fake_tensor import FakeTensorMode

from hilmd.profiling.flops import count_flops, flops_of


def test_linear_by_hand():
    lin = nn.Linear(8, 16)
    x = torch.randn(3, 5, 8)
    # 15 rows · 8 inputs · 16 outputs multiply-adds; bias adds are not counted
    assert flops_of(lin, x) == 2 * 15 * 8 * 16 == 3840
    assert flops_of(lin, x, counting="macs") == 15 * 8 * 16


def test_conv_by_hand():
    conv = nn.Conv2d(3, 4, kernel_size=3, padding=1)
    x = torch.randn(1, 3, 6, 6)
    # every one of the 4·6·6 outputs is a dot product of length 3·3·3
    assert flops_of(conv, x) == 2 * (4 * 6 * 6) * (3 * 3 * 3) == 7776
    conv2 = nn.Conv2d(4, 8, kernel_size=3, stride=2, groups=2)  # 7x7 -> 3x3, 2 in-channels per group
    assert flops_of(conv2, torch.randn(2, 4, 7, 7)) == 2 * (2 * 8 * 3 * 3) * (2 * 3 * 3)


def _qkv(device="cpu"):
    q = torch.randn(2, 4, 10, 8, device=device)
    k = torch.randn(2, 4, 12, 8, device=device)
    v = torch.randn(2, 4, 12, 6, device=device)
    return q, k, v


SDPA_BY_HAND = 2 * 2 * 4 * 10 * 12 * 8 + 2 * 2 * 4 * 10 * 12 * 6  # Q·Kᵀ + A·V = 26880


@pytest.mark.parametrize("where", ["cpu", "meta", "fake"])
def test_fused_attention_is_counted(where):
    if where == "fake":
        with FakeTensorMode():
            q, k, v = _qkv()
            n = flops_of(F.scaled_dot_product_attention, q, k, v)
    else:
        q, k, v = _qkv(where)
        n = flops_of(F.scaled_dot_product_attention, q, k, v)
    assert n == SDPA_BY_HAND
    if where == "cpu":
        # the stock counter misses the CPU kernel once autograd is involved (training) or the
        # mask is causal: this is what the module fixes
        from torch.utils.flop_counter import FlopCounterMode

        # (the fused CPU kernel needs equal head dims for V and Q/K; other shapes take the math path)
        qg, kg, vg = (torch.randn(2, 4, n, 8, requires_grad=True) for n in (10, 12, 12))
        with FlopCounterMode(display=False) as stock:
            F.scaled_dot_product_attention(qg, kg, vg)
        assert stock.get_total_flops() == 0
        assert flops_of(F.scaled_dot_product_attention, qg, kg, vg) == 2 * 2 * 2 * 4 * 10 * 12 * 8
        q2 = torch.randn(2, 4, 12, 8)
        assert flops_of(F.scaled_dot_product_attention, q2, k, v, is_causal=True) == 2 * 2 * 4 * 12 * 12 * (
            8 + 6
        )


def test_attention_backward_cpu_matches_math_path():
    q, k, v = (t.requires_grad_() for t in _qkv())
    with count_flops() as fused:
        F.scaled_dot_product_attention(q, k, v).sum().backward()
    qm, km, vm = (t.detach().to("meta").requires_grad_() for t in (q, k, v))
    with count_flops() as meta:
        F.scaled_dot_product_attention(qm, km, vm).sum().backward()
    # forward 2 matmuls, backward 4 of the same sizes
    assert fused.total == meta.total == 3 * SDPA_BY_HAND


@pytest.mark.parametrize("impl", ["sdpa", "eager"])
def test_clip_attention_layer_by_hand(impl):
    from transformers import CLIPVisionConfig
    from transformers.models.clip.modeling_clip import CLIPAttention

    cfg = CLIPVisionConfig(hidden_size=32, num_attention_heads=4, attention_dropout=0.0)
    cfg._attn_implementation = impl
    attn = CLIPAttention(cfg).eval()
    x = torch.randn(2, 10, 32)
    projections = 4 * 2 * (2 * 10) * 32 * 32  # q, k, v, out: 20 tokens · 32 · 32 each
    scores_and_values = 2 * (2 * 2 * 4 * 10 * 10 * 8)  # D = 32 / 4 heads
    assert flops_of(lambda: attn(x)) == projections + scores_and_values == 189440


def test_llama_attention_meta_equals_cpu():
    """The paper-size profile runs on meta; the count must equal the real CPU count."""
    from transformers import LlamaConfig
    from transformers.models.llama.modeling_llama import LlamaModel

    cfg = LlamaConfig(
        hidden_size=64,
        num_hidden_layers=1,
        num_attention_heads=4,
        num_key_value_heads=2,
        intermediate_size=96,
        vocab_size=50,
    )
    torch.manual_seed(0)
    cpu = LlamaModel(cfg).eval()
    with torch.device("meta"):
        meta = LlamaModel(cfg).eval()
    T = 7
    n_cpu = flops_of(lambda: cpu(inputs_embeds=torch.randn(1, T, 64)))
    n_meta = flops_of(lambda: meta(inputs_embeds=torch.randn(1, T, 64, device="meta")))
    kv = 64 // 4 * 2
    by_hand = (
        2 * T * 64 * (64 + kv + kv + 64)  # q, k, v (GQA: 2 kv heads), o
        + 2 * T * 64 * 96 * 3  # gate, up, down
        + 2 * (2 * 4 * T * T * 16)
    )  # scores + values, 4 query heads of 16
    assert n_cpu == n_meta == by_hand


def test_counting_switch_rejects_unknown():
    with pytest.raises(ValueError, match="flops"):
        with count_flops("gflops"):
            pass


def test_module_total_sees_only_linear_and_conv_modules():
    """A hook-based counter's view: nn.Linear / nn.Conv forward calls only, not F.linear on a module's
    weight, not attention matmuls (what thop / ptflops report)."""
    from hilmd.profiling.flops import module_total

    class Toy(nn.Module):
        def __init__(self):
            super().__init__()
            self.enc = nn.Sequential(nn.Linear(8, 16, bias=False))   # a container is not counted itself
            self.b = nn.Linear(16, 16, bias=False)   # called functionally below
            self.c = nn.Conv1d(16, 4, 1, bias=False)

        def forward(self, x):                        # x: 1 x 10 x 8
            h = self.enc(x)                          # 10 * 8 * 16 MACs
            h = F.linear(h, self.b.weight)           # 10 * 16 * 16, invisible to hooks
            att = (h @ h.transpose(1, 2)).softmax(-1) @ h   # 2 * 10 * 10 * 16, invisible
            return self.c(att.transpose(1, 2))       # 10 * 16 * 4

    toy = Toy()
    with count_flops("macs") as fc:
        toy(torch.randn(1, 10, 8))
    assert fc.total == 10 * 8 * 16 + 10 * 16 * 16 + 2 * 10 * 10 * 16 + 10 * 16 * 4
    assert module_total(fc, toy) == 10 * 8 * 16 + 10 * 16 * 4
    assert module_total(fc, toy, keep=lambda name, m: name != "enc.0") == 10 * 16 * 4
