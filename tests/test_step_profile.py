"""diagnostics.step_profile at the smoke model's size: its figures agree with one another."""

import importlib
import json
import math


def test_step_profile_figures_are_consistent(tmp_path, capsys):
    sp = importlib.import_module("diagnostics.step_profile")
    out = tmp_path / "profile.json"
    assert sp.main(["--scale", "smoke", "--steps", "2", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    printed = capsys.readouterr().out
    parts = rec["parts"]
    assert {"vision", "llm", "detector", "other"} <= set(parts)
    assert sum(p["forward_macs"] for p in parts.values()) == rec["macs"]["forward"]    # the parts make the total
    assert all(p["forward_macs"] >= 0 for p in parts.values()) and parts["llm"]["forward_macs"] > 0
    # the backward of the trainable parts: more than nothing, less than 2x the forward (weights + inputs)
    assert 0 < rec["macs"]["backward"] <= 2 * rec["macs"]["forward"]
    assert rec["macs"]["total"] == rec["macs"]["forward"] + rec["macs"]["backward"]
    assert rec["step_s"]["min"] <= rec["step_s"]["median"] and rec["step_cpu_s"]["median"] > 0
    assert rec["step_gmacs"] == rec["macs"]["total"] / rec["step_s"]["median"] / 1e9
    peak = max(rec["rates"]["matmul_gmacs"], rec["rates"]["conv_gmacs"])
    assert math.isclose(rec["fraction_of_peak"], rec["step_gmacs"] / peak) and 0 < rec["fraction_of_peak"] <= 1
    assert rec["fraction_of_peak_cpu"] > 0
    assert all(p["forward_s"] > 0 for name, p in parts.items() if name != "other")
    assert rec["batch_size"] == 4 and rec["machine"]["torch"]["cpu_capability"]
    assert f"{100 * rec['fraction_of_peak']:.3g} % of the peak" in printed and "fp32 matmul 1024³" in printed
