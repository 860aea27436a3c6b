"""Evaluation as a callback: the torchmetrics BoxIoU gives compute_metrics' numbers; EvaluationWriter
writes <stage>_predictions.json / <stage>_metrics.json and logs <stage>/<metric> for any module whose
eval steps return predictions (a toy one here, no HiLMD needed)."""

from __future__ import annotations

import json
import random

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from hilmd.evaluation import compute_metrics
from hilmd.evaluation.callback import EvaluationWriter
from hilmd.evaluation.iou_metric import BoxIoU, id_key


def _box(rng: random.Random, max_side: float = 0.5) -> list[float]:
    w, h = rng.uniform(0.005, max_side), rng.uniform(0.005, max_side)
    x, y = rng.uniform(0, 1 - w), rng.uniform(0, 1 - h)
    return [x, y, x + w, y + h]


def _split(n: int, seed: int = 0, str_ids: bool = False):
    rng = random.Random(seed)
    anns, preds = [], []
    for k in range(n):
        i = f"clip-{k}" if str_ids else k
        gt = _box(rng, rng.choice([0.02, 0.08, 0.6]))          # small, medium and large objects
        anns.append({"id": i, "caption": "a car.", "boxes": gt})
        pred = None if k % 7 == 3 else (gt if k % 5 == 0 else _box(rng))
        preds.append({"id": i, "image_id": str(i), "caption": "a car.", "boxes": pred})
    return anns, preds


@pytest.mark.parametrize("str_ids", [False, True])
@pytest.mark.parametrize("bins", [(0.001024, 0.009216), (0.01, 0.1)])
def test_box_iou_metric_equals_compute_metrics(str_ids, bins):
    anns, preds = _split(40, seed=3, str_ids=str_ids)
    want = compute_metrics(anns, [p if p["boxes"] else {**p, "boxes": [0.0] * 4} for p in preds],
                           metrics=["iou"], size_bins=bins)
    metric = BoxIoU(bins)
    for lo in range(0, 40, 6):           # batches of 6; then a repeat of the first batch (padding)
        chunk = slice(lo, lo + 6)
        metric.update([a["id"] for a in anns[chunk]], [p["boxes"] for p in preds[chunk]],
                      [a["boxes"] for a in anns[chunk]])
    metric.update([a["id"] for a in anns[:3]], [[0.0, 0.0, 1.0, 1.0]] * 3, [a["boxes"] for a in anns[:3]])
    got = metric.compute()
    assert int(got["n"]) == 40
    assert want["size_bins"]["n_small"] > 0 and want["size_bins"]["n_large"] > 0
    for key in ("miou", "iou_s", "iou_m", "iou_l"):
        if want[key] is None:
            assert torch.isnan(got[key])
        else:
            assert float(got[key]) == pytest.approx(want[key], rel=1e-12), key
    metric.reset()
    metric.update([0], [None], [[0.1, 0.1, 0.2, 0.2]])
    assert float(metric.compute()["miou"]) == 0.0


def test_box_iou_rejects_bad_boxes_and_ids():
    metric = BoxIoU()
    with pytest.raises(ValueError, match="id 7: predicted box .* not normalized"):
        metric.update([7], [[0, 0, 500, 300]], [[0.1, 0.1, 0.2, 0.2]])
    with pytest.raises(ValueError, match="2 ids, 1 predicted"):
        metric.update([1, 2], [[0, 0, 1, 1]], [[0, 0, 1, 1], [0, 0, 1, 1]])
    with pytest.raises(ValueError, match="int or str"):
        id_key(1.5)
    assert id_key("a") == id_key("a") != id_key("b") and 0 <= id_key("a") < 2**63


class _Rows(Dataset):
    def __init__(self, anns, preds):
        self.anns, self.preds = anns, preds

    def __len__(self):
        return len(self.anns)

    def __getitem__(self, k):
        return k


class _Guess(L.LightningModule):
    """Predicts the split's prepared rows (no model): what EvaluationWriter needs from a module."""

    def __init__(self, anns, preds):
        super().__init__()
        self.anns, self.preds = anns, preds
        self.w = torch.nn.Parameter(torch.zeros(1))

    def _batch(self, ks):
        return {"id": [self.anns[k]["id"] for k in ks], "image_id": [str(k) for k in ks],
                "caption": [self.anns[k]["caption"] for k in ks], "has_box": torch.ones(len(ks), dtype=torch.bool),
                "box": torch.tensor([self.anns[k]["boxes"] for k in ks])}

    def transfer_batch_to_device(self, batch, device, dataloader_idx):
        return self._batch(batch.tolist())

    def test_step(self, batch, batch_idx):
        return {"loss": self.w.sum(), "predictions": [self.preds[self._index(i)] for i in batch["id"]]}

    def _index(self, i):
        return next(k for k, a in enumerate(self.anns) if a["id"] == i)

    def evaluation_record(self):
        return {"metrics": ["bleu", "iou"], "size_bins": (0.01, 0.1), "decoding": {"num_beams": 1}}


def test_writer_files_and_logs(tmp_path):
    anns, preds = _split(10, seed=1)
    module = _Guess(anns, preds)
    trainer = L.Trainer(default_root_dir=tmp_path, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, accelerator="cpu", callbacks=[EvaluationWriter()])
    trainer.test(module, DataLoader(_Rows(anns, preds), batch_size=4), verbose=False)
    written = json.loads((tmp_path / "test_predictions.json").read_text())
    assert written == preds                                  # every row, in order, as the steps returned them
    metrics = json.loads((tmp_path / "test_metrics.json").read_text())
    scored = [p if p["boxes"] else {**p, "boxes": [0.0] * 4} for p in preds]
    # the references as the batch carries them (float32 boxes)
    refs = [{**a, "boxes": torch.tensor(a["boxes"]).tolist()} for a in anns]
    want = compute_metrics(refs, scored, metrics=["bleu", "iou"], size_bins=(0.01, 0.1))
    assert metrics["miou"] == want["miou"] and metrics["bleu4"] == want["bleu4"]
    assert metrics["n_no_box"] == sum(p["boxes"] is None for p in preds) > 0
    assert metrics["size_bins"] == [0.01, 0.1] and metrics["decoding"] == {"num_beams": 1}
    logged = trainer.callback_metrics
    assert float(logged["test/miou"]) == pytest.approx(want["miou"], rel=1e-6)
    assert float(logged["test/bleu4"]) == pytest.approx(want["bleu4"], rel=1e-6)
    assert float(logged["test/n"]) == 10
