"""Checkpoints hold the trainable weights only, reload into the same config, refuse another one;
validation writes predictions and metrics; the YAML configs build through LightningCLI."""

import json

import lightning as L
import pytest
import torch
from model_helpers import tiny_batch, tiny_model, tiny_settings
from torch.utils.data import DataLoader

from hilmd.model import HiLMD


class _Fixed(torch.utils.data.Dataset):
    def __init__(self, batch):
        self.batch = batch

    def __len__(self):
        return 1

    def __getitem__(self, i):
        return self.batch


def _loader(batch):
    return DataLoader(_Fixed(batch), batch_size=None)


def test_checkpoint_saves_reloads_and_generates_the_same(tmp_path, monkeypatch):
    calls = []

    def fake_metrics(annotations, predictions, metrics=None, size_bins=(0.001024, 0.009216)):
        calls.append((annotations, predictions))
        return {"bleu4": 1.0, "miou": 2.0, "n": len(predictions)}

    import hilmd.evaluation.callback as callback

    monkeypatch.setattr(callback, "compute_metrics", fake_metrics)

    model = tiny_model(seed=0, optim={"lr_mllm": 1e-2, "lr_spatial": 1e-2})
    batch = tiny_batch(model)
    trainer = L.Trainer(max_steps=2, default_root_dir=tmp_path, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                        accelerator="cpu", callbacks=[callback.EvaluationWriter()])
    trainer.fit(model, _loader(batch), _loader(batch))
    assert len(calls) == 2 and all(len(c[1]) == 2 for c in calls)     # one validation per epoch
    metrics = json.loads((tmp_path / "val_metrics.json").read_text())
    assert metrics["miou"] == 2.0 and "size_bins" in metrics and "decoding" in metrics and "n_missing" in metrics
    preds = json.loads((tmp_path / "val_predictions.json").read_text())
    assert {p["id"] for p in preds} == {0, 1} and all(len(p["boxes"]) == 4 for p in preds)
    assert trainer.callback_metrics["val/bleu4"] == 1.0                           # compute_metrics' numbers
    # ... but the IoU logged comes from the torchmetrics BoxIoU over the predictions written
    from hilmd.evaluation.detection import detection_metrics

    want = detection_metrics([a["boxes"] for a in calls[-1][0]], [p["boxes"] for p in preds])["miou"]
    assert float(trainer.callback_metrics["val/miou"]) == pytest.approx(want, rel=1e-6)

    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)
    state = torch.load(path, weights_only=True)["state_dict"]
    assert not any(k.startswith(("vision.vit.", "llm.model.")) for k in state)    # trainable only
    trainable = {n for g in model.trainable_parameter_groups().values() for n, _ in g}
    assert trainable <= set(state)
    assert any(k.endswith("running_mean") for k in state)                         # BatchNorm statistics

    model.eval()
    expected = model.generate(batch)
    torch.manual_seed(0)                    # same config and seed: the same random frozen weights
    fresh = HiLMD(**tiny_settings(optim={"lr_mllm": 1e-2, "lr_spatial": 1e-2})).eval()
    assert fresh.generate(batch) != expected                                        # training changed it
    torch.manual_seed(0)
    reloaded = HiLMD.load_from_checkpoint(path).eval()
    assert reloaded.generate(batch) == expected


def test_loading_a_checkpoint_of_another_config_names_the_keys():
    state = tiny_model().state_dict()
    other = tiny_model(spatial={"num_p_adapters": 4})
    with pytest.raises(RuntimeError, match=r"missing keys: \['vision\.p_adapters\.0\."):
        other.load_state_dict(state)
    wider = tiny_model(vision={"st_adapter_dim": 4})
    with pytest.raises(RuntimeError, match="shape mismatches: .*vision.st_adapters"):
        wider.load_state_dict(state)
    tiny_model().load_state_dict(state)     # the same config loads strictly


@pytest.mark.parametrize("base", [None, "minigpt4", "video_llama", "blip2", "instructblip"])
def test_configs_build_through_lightning_cli(base):
    from lightning.pytorch.cli import LightningCLI

    files = ["configs/hilmd.yaml"] + ([f"configs/base/{base}.yaml"] if base else []) + ["configs/scale/smoke.yaml"]
    args = [a for f in files for a in ("--config", f)]
    cli = LightningCLI(L.LightningModule, L.LightningDataModule, subclass_mode_model=True, subclass_mode_data=True, run=False, args=args,
                       save_config_callback=None, trainer_defaults={"logger": False})
    m = cli.model
    assert isinstance(m, HiLMD)
    s = m.settings
    if base is None:
        assert s["spatial"].num_p_adapters == 3 and s["loss"].lambda_det == 2.0 and m.detector_source == "hrs"
        assert s["optim"].lr_mllm == 1e-4 and s["optim"].lr_spatial == 4e-4
    else:
        assert m.spatial_encoder is None and m.detector_source == "visual_tokens"
        assert m.vision.st_adapters is None          # the bases have no ST-Adapters ...
        assert m.vision.video == (base == "video_llama")   # ... Video-LLaMA reads every frame apart
        assert type(m.projection).__name__ == {"video_llama": "VideoQFormerProjection", "minigpt4": "QFormerProjection",
                                               "blip2": "QFormerProjection", "instructblip": "QFormerProjection"}[base]
        assert m.projection.instruction_aware == (base == "instructblip")
