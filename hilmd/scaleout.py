"""Scale-out: one code path from 1 CPU process to 8 GPUs (configs/trainer/{default,ddp,fsdp}.yaml).

* ``GlobalBatch`` (a Lightning callback): the paper trains with a global batch of 64. The number of
  micro-batches accumulated per optimizer step is derived when ``fit`` starts from the per-device
  batch size of the train DataLoader and the world size (devices x nodes):

      accumulate = global_batch / (per_device_batch * world_size)

  and it is an error (raised before any step runs) when that is not a whole number.
* ``launcher_num_nodes``: the number of nodes the launcher started (SLURM's ``srun``, or
  ``torchrun --nnodes``), read through Lightning's cluster environments; the CLI sets
  ``trainer.num_nodes`` from it, so one trainer config (``configs/trainer/ddp.yaml``) serves 1 or N
  nodes, and ``GlobalBatch`` counts them (``trainer.world_size`` = devices x nodes).
* ``HiLMDDDPStrategy``: DDP with ``find_unused_parameters=False``. Frozen modules are outside the
  gradient sync because their parameters have ``requires_grad=False`` (HiLMD declares them in one
  place); DDP only registers buckets for parameters that require grad. ``check_frozen_outside_sync``
  verifies that after the model is wrapped.
* ``HiLMDFSDPStrategy``: FSDP with ``use_orig_params=True`` (flat parameters may then mix frozen
  and trainable tensors; only the trainable ones get gradients and optimizer state) and a wrapping
  policy around the transformer blocks of the ViT, the Q-Former and the LLM, so that the frozen 7B
  LLM is sharded block by block instead of gathered whole.

* Exact resume: the DataModules train from a ``ResumableDataLoader`` over a
  ``ResumableRandomSampler`` (RandomSampler's order, uninterrupted; Lightning saves and restores the
  loader's state, so ``fit --ckpt_path`` resumes mid-epoch on the same samples with the same RNG).
  ``ResumableSampler`` + ``ResumableSampling`` serve loops with ``use_distributed_sampler=False``.

Activation checkpointing of the ViT is a *model* setting (``model.init_args.vision.
gradient_checkpointing``, see docs/profile.md): the ViT is frozen and stays in eval mode, so the
strategy's checkpointing (which checks ``training``) is not the right tool for it.
"""

from __future__ import annotations

from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.strategies import DDPStrategy, FSDPStrategy
from torch import nn

PAPER_GLOBAL_BATCH = 64


def accumulation_steps(global_batch: int, per_device_batch: int, world_size: int) -> int:
    """Micro-batches per optimizer step so that ``per_device_batch * world_size * k == global_batch``."""
    if global_batch <= 0 or per_device_batch <= 0 or world_size <= 0:
        raise ValueError(
            f"global_batch={global_batch}, per_device_batch={per_device_batch} and "
            f"world_size={world_size} must be positive"
        )
    per_step = per_device_batch * world_size
    if global_batch % per_step:
        raise ValueError(
            f"the global batch {global_batch} is not divisible by per-device batch {per_device_batch} x "
            f"{world_size} device(s) = {per_step}; choose data.init_args.batch_size and trainer.devices "
            f"(x trainer.num_nodes) so that their product divides {global_batch}"
        )
    return global_batch // per_step


def launcher_num_nodes(env: dict | None = None) -> int | None:
    """Nodes of this launch as its launcher tells them, or None outside one: SLURM (a batch job's
    ``srun``: ``SLURM_NNODES``) or torchrun (``GROUP_WORLD_SIZE``, else ``WORLD_SIZE / LOCAL_WORLD_SIZE``)."""
    import os
    from unittest import mock

    from lightning.fabric.plugins.environments import SLURMEnvironment, TorchElasticEnvironment

    env = dict(os.environ if env is None else env)
    with mock.patch.dict(os.environ, env, clear=True):
        if TorchElasticEnvironment.detect():
            if env.get("GROUP_WORLD_SIZE"):
                return int(env["GROUP_WORLD_SIZE"])
            local = int(env.get("LOCAL_WORLD_SIZE") or 1)
            return max(1, int(env["WORLD_SIZE"]) // local)
        if SLURMEnvironment.detect() and env.get("SLURM_NNODES"):
            return int(env["SLURM_NNODES"])
    return None


def resolve_num_nodes(configured, env: dict | None = None) -> int:
    """``trainer.num_nodes``: the launcher's count when the config leaves it at 1 (or null); a config
    that names another count than the launcher's is an error naming both."""
    launched = launcher_num_nodes(env)
    configured = 1 if configured in (None, "None") else int(configured)
    if launched is None or launched == configured:
        return configured
    if configured == 1:
        return launched
    raise ValueError(f"trainer.num_nodes={configured} but the launcher started {launched} nodes; "
                     f"leave trainer.num_nodes out (it follows the launcher)")


def _train_batch_size(trainer: pl.Trainer) -> int:
    dm = trainer.datamodule
    if dm is not None and getattr(dm, "batch_size", None):
        return int(dm.batch_size)
    loader = trainer.fit_loop._data_source.dataloader()
    if getattr(loader, "batch_size", None):
        return int(loader.batch_size)
    raise ValueError(
        "GlobalBatch: cannot find the per-device batch size (no datamodule.batch_size, "
        "no DataLoader.batch_size)"
    )


class GlobalBatch(Callback):
    """Sets ``trainer.accumulate_grad_batches`` from the global batch and the world size."""

    def __init__(self, global_batch: int = PAPER_GLOBAL_BATCH, per_device_batch: int | None = None):
        self.global_batch = global_batch
        self.per_device_batch = per_device_batch
        self.accumulate: int | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if stage != "fit":
            return
        per_device = self.per_device_batch or _train_batch_size(trainer)
        k = accumulation_steps(self.global_batch, per_device, trainer.world_size)
        if trainer.accumulate_grad_batches not in (1, k):
            raise ValueError(
                f"trainer.accumulate_grad_batches={trainer.accumulate_grad_batches} contradicts the "
                f"global batch {self.global_batch} (which needs {k}); leave it at 1"
            )
        trainer.accumulate_grad_batches = k
        self.accumulate = k

    def state_dict(self) -> dict[str, Any]:
        return {"global_batch": self.global_batch, "accumulate": self.accumulate}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict.get("global_batch") not in (None, self.global_batch):
            raise ValueError(
                f"the checkpoint was trained with global batch {state_dict['global_batch']}, "
                f"this run asks for {self.global_batch}"
            )


def synced_parameter_names(ddp_module: nn.Module) -> list[str]:
    """Names of the parameters DDP's reducer all-reduces (DDP buckets those that require grad)."""
    names = {id(p): n for n, p in ddp_module.module.named_parameters()}
    params = ddp_module._build_params_for_reducer()[0]
    return [names[id(p)] for p in params]


def check_frozen_outside_sync(ddp_module: nn.Module) -> None:
    """Raise when a parameter with ``requires_grad=False`` is part of DDP's gradient all-reduce."""
    trainable = {n for n, p in ddp_module.module.named_parameters() if p.requires_grad}
    synced = set(synced_parameter_names(ddp_module))
    if synced - trainable:
        raise AssertionError(f"frozen parameters in the gradient sync: {sorted(synced - trainable)[:5]}")


class HiLMDDDPStrategy(DDPStrategy):
    """DDP without the unused-parameter search (an ablation that is off constructs nothing)."""

    def __init__(self, **kwargs):
        kwargs.setdefault("find_unused_parameters", False)
        super().__init__(**kwargs)

    def configure_ddp(self) -> None:
        super().configure_ddp()
        check_frozen_outside_sync(self.model)


def transformer_block_classes() -> set[type[nn.Module]]:
    """The block classes FSDP wraps one by one: ViT / Q-Former / LLM layers (transformers)."""
    from transformers.models.blip_2 import modeling_blip_2 as b2
    from transformers.models.clip import modeling_clip as clip
    from transformers.models.llama import modeling_llama as llama
    from transformers.models.opt import modeling_opt as opt

    return {
        b2.Blip2EncoderLayer,
        b2.Blip2QFormerLayer,
        clip.CLIPEncoderLayer,
        llama.LlamaDecoderLayer,
        opt.OPTDecoderLayer,
    }


class HiLMDFSDPStrategy(FSDPStrategy):
    """FSDP with ``use_orig_params=True`` and one FSDP unit per transformer block."""

    def __init__(self, **kwargs):
        kwargs.setdefault("use_orig_params", True)
        kwargs.setdefault("auto_wrap_policy", transformer_block_classes())
        super().__init__(**kwargs)


# -- exact resume ----------------------------------------------------------------------------------
class ResumableSampler(torch.utils.data.Sampler):
    """A seeded per-epoch permutation (or the identity) that can start an epoch part-way through.

    The order of epoch e depends on ``seed`` and e only (not on the global RNG), and
    ``skip_batches`` (set by ``ResumableSampling`` when a run resumes mid-epoch) drops the batches
    the interrupted run had already trained on. Lightning calls ``set_epoch`` at each epoch start.
    Under DDP, ``ResumableSampling`` shards it by rank (set ``use_distributed_sampler=False``: a
    sampler Lightning wraps would be reshuffled by its DistributedSamplerWrapper).
    """

    def __init__(
        self, n: int, batch_size: int, shuffle: bool = True, seed: int = 0, order: list[int] | None = None
    ):
        self.n, self.batch_size, self.shuffle, self.seed = n, batch_size, shuffle, seed
        self.order = list(order) if order is not None else None
        self.epoch = 0
        self.rank, self.world_size = 0, 1
        self._skip: tuple[int, int] | None = None  # (epoch, batches of this rank) to drop on the next pass

    def shard(self, rank: int, world_size: int) -> None:
        """Take every ``world_size``-th index from ``rank`` (DistributedSampler's split, no padding:
        use a data set size divisible by the world size). Use with ``use_distributed_sampler=False``."""
        self.rank, self.world_size = rank, world_size

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def resume(self, epoch: int, batches: int) -> None:
        self._skip = (epoch, batches)

    def indices(self, epoch: int) -> list[int]:
        if self.order is not None:
            return list(self.order)
        if not self.shuffle:
            return list(range(self.n))
        g = torch.Generator().manual_seed(self.seed * 100_003 + epoch)
        return torch.randperm(self.n, generator=g).tolist()

    def __iter__(self):
        idx = self.indices(self.epoch)[self.rank :: self.world_size]
        if self._skip is not None and self._skip[0] == self.epoch:
            idx = idx[self._skip[1] * self.batch_size :]
        self._skip = None
        return iter(idx)

    def __len__(self) -> int:
        return len(self.indices(self.epoch)[self.rank :: self.world_size])


def _rng_state() -> dict[str, Any]:
    import random

    import numpy as np

    np_state = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "python": random.getstate(),
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype("int64")), *np_state[2:]],
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    import random

    import numpy as np

    torch.set_rng_state(state["torch"])
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state((n[0], n[1].numpy().astype("uint32"), *n[2:]))
    if state.get("cuda") is not None and torch.cuda.is_available() and len(state["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(state["cuda"])


class ResumableSampling(Callback):
    """Saves the sampler position and the RNG states in every checkpoint; restores both on resume.

    Everything it stores is tensors, ints and strings, so the checkpoint loads with
    ``torch.load(weights_only=True)``.
    """

    def __init__(self, sampler: ResumableSampler):
        self.sampler = sampler
        self._restore: dict[str, Any] | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        self._trainer = trainer
        self.sampler.shard(trainer.global_rank, trainer.world_size)

    def state_dict(self) -> dict[str, Any]:
        trainer = self._trainer
        # batches of this epoch already run, the one being checkpointed included
        done = trainer.fit_loop.epoch_loop.batch_progress.current.processed
        return {"epoch": int(trainer.current_epoch), "batches": int(done), "rng": _rng_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        # runs after ``setup`` and before the first batch of the resumed epoch is drawn
        self.sampler.set_epoch(state_dict["epoch"])
        self.sampler.resume(state_dict["epoch"], state_dict["batches"])
        _set_rng_state(state_dict["rng"])


# -- exact resume of the DataModules' training order (Lightning's stateful-dataloader mechanism) -------
class _SkipMixin:
    """A sampler whose next pass can start part-way through (``_pending``: how many indices to drop)."""

    _pending: tuple[Any, int] | None = None

    def _take_pending(self) -> tuple[Any, int]:
        pending, self._pending = self._pending, None
        return pending if pending is not None else (None, 0)


class ResumableRandomSampler(_SkipMixin, torch.utils.data.RandomSampler):
    """``RandomSampler`` (no replacement) whose epoch can be resumed part-way through.

    Uninterrupted, it yields exactly RandomSampler's sequence: the same draws, at the same moments
    (lazily at the first index, a second ``randperm`` only when the pass is run to its end), from the
    generator it is given, or from a seed drawn from the global torch RNG when none is given. It
    records where each pass started (the generator's state, or that seed); ``resume(start, skip)``
    makes the next pass start from such a state and drop its first ``skip`` indices. Being a
    RandomSampler, Lightning's DDP path replaces it by a DistributedSampler exactly as it does today.
    """

    def __init__(self, data_source, generator: torch.Generator | None = None):
        super().__init__(data_source, replacement=False, generator=generator)
        self.epoch_start: dict[str, Any] | None = None

    def resume(self, start: dict[str, Any], skip: int) -> None:
        self._pending = (start, int(skip))

    def __iter__(self):
        n = len(self.data_source)
        start, skip = self._take_pending()
        if self.generator is not None:
            generator = self.generator
            if start is not None:
                generator.set_state(start["generator"])
            self.epoch_start = {"generator": generator.get_state()}
        else:
            seed = int(start["seed"]) if start is not None else int(torch.empty((), dtype=torch.int64).random_().item())
            generator = torch.Generator()
            generator.manual_seed(seed)
            self.epoch_start = {"seed": seed}
        for k in range(self.num_samples // n):
            order = torch.randperm(n, generator=generator).tolist()
            yield from (order[skip:] if k == 0 else order)
        yield from torch.randperm(n, generator=generator).tolist()[: self.num_samples % n]


class ResumableSequentialSampler(_SkipMixin, torch.utils.data.SequentialSampler):
    """``SequentialSampler`` whose next pass can drop its first indices (an unshuffled resume)."""

    def resume(self, start, skip: int) -> None:
        self._pending = (None, int(skip))

    def __iter__(self):
        _, skip = self._take_pending()
        return iter(range(skip, len(self.data_source)))


class ResumableDataLoader(torch.utils.data.DataLoader):
    """A DataLoader that Lightning saves and restores (it has ``state_dict`` / ``load_state_dict``).

    Lightning stores ``state_dict()`` in each checkpoint (``loops.fit_loop.state_dict.combined_loader``)
    and calls ``load_state_dict`` when ``fit(ckpt_path=...)`` resumes, before the resumed epoch's
    first batch is drawn. The state: where the interrupted epoch's order started, how many of its
    samples were trained on (``progress()`` batches x batch size, read from the trainer: the loader
    itself runs ahead of training), and the torch / Python / NumPy RNG states (dropout), all as
    tensors and ints (``torch.load(weights_only=True)`` reads them). A resumed run then trains on
    the same samples in the same order with the same random numbers as an uninterrupted one.
    """

    def __init__(self, *args, progress=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.progress = progress

    def _reiterates_without_new_iterator(self) -> bool:
        # persistent workers: the next epoch reuses the iterator (no new draw of its base seed)
        return bool(self.persistent_workers and self.num_workers > 0)

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"rng": _rng_state()}
        sampler = self.sampler
        batches = int(self.progress()) if self.progress is not None else 0
        state["consumed"] = min(batches * int(self.batch_size or 1), len(self.dataset))
        state["size"] = len(self.dataset)
        if isinstance(sampler, _SkipMixin):
            if isinstance(sampler, ResumableRandomSampler) and sampler.epoch_start is not None:
                state["epoch_start"] = sampler.epoch_start
                if sampler.generator is not None:
                    state["generator_now"] = sampler.generator.get_state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        import warnings

        sampler = self.sampler
        consumed, size = int(state.get("consumed", 0)), int(state.get("size", len(self.dataset)))
        if not isinstance(sampler, _SkipMixin):   # e.g. the DistributedSampler Lightning puts in under DDP
            if 0 < consumed < size:
                warnings.warn(f"the checkpoint stopped {consumed} samples into an epoch, and this run's sampler "
                              f"({type(sampler).__name__}) cannot resume part-way: the epoch restarts from its "
                              f"first batch", stacklevel=2)
        elif size != len(self.dataset):
            raise ValueError(f"the checkpoint's training set had {size} samples, this run's has "
                             f"{len(self.dataset)}: not the same data, the order cannot be resumed")
        elif isinstance(sampler, ResumableRandomSampler) and "epoch_start" in state:
            if consumed < size or sampler.generator is None:   # part-way: the same order, its first samples dropped
                sampler.resume(state["epoch_start"], consumed if consumed < size else 0)
                if consumed >= size:   # no generator: a new seed from the restored global RNG
                    sampler._pending = None
            else:   # the epoch was complete: the next one starts where the generator was
                g = torch.Generator()
                g.set_state(state["generator_now"])
                if not self._reiterates_without_new_iterator():
                    torch.empty((), dtype=torch.int64).random_(generator=g)   # the new iterator's base seed
                sampler.resume({"generator": g.get_state()}, 0)
        elif consumed < size:
            sampler.resume(None, consumed)
        if "rng" in state:
            _set_rng_state(state["rng"])
