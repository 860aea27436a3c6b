"""DataModules yielding the batch of ``docs/architecture.md`` (checked by ``hilmd.batch.check_batch``).

``DramaRolispDataModule``: DRAMA-ROLISP json + the raw DRAMA root -> video (L frames, the last
included), HR frame(s), prompt + caption tokens with the answer mask, the risk box, the annotation
id. With ``synthetic`` set and no ``integrated_output_v2.json`` in ``drama_root``, the synthetic
benchmark is generated there first; the ROLISP split is built into ``rolisp_dir`` (default
``<drama_root>/rolisp``) when missing. Both steps are idempotent and safe when two processes run
them at once (a file lock, and writes into a temporary folder renamed into place).

Bad samples (missing / unreadable keyframe or video, empty caption, zero-area or out-of-image box,
malformed JSON, duplicate id): ``on_bad_sample="error"`` raises an error naming the file and the
annotation; ``"skip"`` leaves them out and reports the counts when ``setup`` ends (files that
exist but fail to decode are found when loaded: they are skipped in the collate function, counted
once per sample across DataLoader workers and epochs, and reported at ``teardown``, which writes
``skips.json`` into the run directory (the trainer's ``default_root_dir``)).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import multiprocessing as mp
import os
import shutil
import sys
import warnings
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from hilmd.batch import check_batch
from hilmd.data.drama import build_rolisp, image_size, path_inside
from hilmd.data.frames import ClipLoader, FrameError, find_video
from hilmd.data.rolisp import RolispFormatError, Skipped, load_rolisp
from hilmd.scaleout import ResumableDataLoader, ResumableRandomSampler, ResumableSequentialSampler

SPLITS = ("train", "val", "test")


@contextlib.contextmanager
def file_lock(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _worker_init(_worker_id: int) -> None:
    import cv2

    cv2.setNumThreads(1)


def bad_sample_flags(n: int):
    """One flag per sample, shared with the DataLoader workers: set when the sample is skipped at load
    time (so that a bad file is counted once, whichever worker and epoch meets it)."""
    return mp.get_context().RawArray("b", max(n, 1))


class Collate:
    """Stacks samples and tokenizes with the model's TextProcessor. Picklable for workers.

    ``None`` samples (skipped at load time with ``on_bad_sample="skip"``) are dropped here and
    counted in the shared counter.
    """

    def __init__(self, text_processor, counter=None):
        self.tp = text_processor
        self.counter = counter

    def __call__(self, samples):
        good = [s for s in samples if s is not None]
        if len(good) < len(samples) and self.counter is not None:
            with self.counter.get_lock():
                self.counter.value += len(samples) - len(good)
        if not good:
            raise FrameError(f"every sample of a batch of {len(samples)} was unreadable (see the warnings above)")
        has_box = torch.tensor([bool(s["has_box"]) for s in good], dtype=torch.bool)
        boxes = [s["box"].tolist() if s["has_box"] else None for s in good]
        prompts = [s["prompt"] for s in good]
        tok = self.tp([s["caption"] for s in good], boxes, prompts)
        batch = {
            "video": torch.stack([s["video"] for s in good]),
            "hr": torch.stack([s["hr"] for s in good]),
            "box": torch.stack([s["box"] for s in good]).float(),
            "has_box": has_box,
            **tok,
            "id": [s["id"] for s in good],
            "image_id": [s["image_id"] for s in good],
            "caption": [s["caption"] for s in good],
            "prompt": [s["prompt"] if s["prompt"] is not None else self.tp.prompt for s in good],
        }
        check_batch(batch)
        return batch


class ClipDataset(Dataset):
    """Samples = dicts with id, image_id, caption, box (or None), keyframe / video / frames paths."""

    def __init__(self, samples: list[dict], loader: ClipLoader, on_bad_sample: str = "error", prompt=None,
                 cache_frames: bool = False):
        self.samples, self.loader, self.on_bad_sample, self.prompt = samples, loader, on_bad_sample, prompt
        # cache_frames: decoded, resized frames kept as uint8 after their first load (per worker
        # process; persistent workers keep them across epochs). k/255 is recomputed exactly as the
        # loader computes it, so a cached sample is bit-identical to a fresh one.
        self.cache: dict[int, tuple[torch.Tensor, torch.Tensor]] | None = {} if cache_frames else None
        self.bad = bad_sample_flags(len(samples))

    def __len__(self):
        return len(self.samples)

    def _frames(self, i: int, s: dict) -> tuple[torch.Tensor, torch.Tensor]:
        if self.cache is not None and i in self.cache:
            v, h = self.cache[i]
            return v.float().div_(255.0), h.float().div_(255.0)
        video, hr = self.loader.load(s.get("keyframe"), s.get("video"), s["id"], s.get("frames"))
        if self.cache is not None:
            self.cache[i] = (video.mul(255.0).round_().to(torch.uint8), hr.mul(255.0).round_().to(torch.uint8))
        return video, hr

    def __getitem__(self, i):
        s = self.samples[i]
        try:
            video, hr = self._frames(i, s)
        except FrameError as e:
            if self.on_bad_sample == "skip":
                if not self.bad[i]:   # warned and counted once per sample, not once per epoch
                    self.bad[i] = 1
                    warnings.warn(f"skipping sample: {e}", stacklevel=1)
                return None
            raise
        box = s.get("box")
        return {
            "video": video, "hr": hr,
            "box": torch.tensor(box if box is not None else [0.0, 0.0, 0.0, 0.0], dtype=torch.float32),
            "has_box": box is not None,
            "id": s["id"], "image_id": s["image_id"], "caption": s["caption"],
            "prompt": s.get("prompt", self.prompt),
        }


class _ClipDataModule(L.LightningDataModule):
    """What the three DataModules share: frame settings, loaders, text processor, skip reports."""

    has_box = True

    def __init__(self, video_size: int = 224, num_frames: int = 5, hr_size: int = 1000, hr_frame: str = "last",
                 num_hr_frames: int = 1, batch_size: int = 8, num_workers: int = 0, on_bad_sample: str = "error",
                 limit_train: int | None = None, limit_val: int | None = None, limit_test: int | None = None,
                 prompt: str | None = None, seed: int | None = None, shuffle: bool = True, pin_memory: bool = False,
                 cache_frames: bool = False, eval_batch_size: int | None = None):
        super().__init__()
        from hilmd.config_check import check_data_settings

        check_data_settings({"batch_size": batch_size, "eval_batch_size": eval_batch_size, "video_size": video_size,
                             "hr_size": hr_size, "num_frames": num_frames, "num_hr_frames": num_hr_frames,
                             "num_workers": num_workers}, prefix="")
        self.cache_frames = bool(cache_frames)
        # validation / test / predict batches; null: batch_size. Generation is token by token, so a
        # larger eval batch runs it in fewer, better-filled calls (no gradients are kept).
        self.eval_batch_size = int(eval_batch_size) if eval_batch_size is not None else None
        if on_bad_sample not in ("error", "skip"):
            raise ValueError(f"on_bad_sample must be 'error' or 'skip', got {on_bad_sample!r}")
        self.loader = ClipLoader(video_size, num_frames, hr_size, hr_frame, num_hr_frames)
        self.batch_size, self.num_workers = int(batch_size), int(num_workers)
        cap = os.environ.get("HILMD_NUM_WORKERS")  # tests / CI cap the workers (tests/conftest.py)
        if cap not in (None, ""):
            self.num_workers = min(self.num_workers, int(cap))
        self.on_bad_sample = on_bad_sample
        self.limits = {"train": limit_train, "val": limit_val, "test": limit_test}
        self.prompt, self.shuffle, self.pin_memory = prompt, bool(shuffle), bool(pin_memory)
        self.seed = None if seed is None else int(seed)
        self.text_processor = None
        self.datasets: dict[str, ClipDataset] = {}
        self.skipped: dict[str, Skipped] = {}
        self.skipped_files: list[str] = []   # files left out with on_bad_sample: skip, where a module names them

    # -- to implement ---------------------------------------------------------------------------
    def load_split(self, split: str, skipped: Skipped) -> list[dict]:
        raise NotImplementedError

    def make_dataset(self, samples: list[dict]) -> Dataset:
        return ClipDataset(samples, self.loader, self.on_bad_sample, self.prompt, self.cache_frames)

    # -- Lightning ------------------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        if self.text_processor is None:
            lm = getattr(self.trainer, "lightning_module", None) if self.trainer is not None else None
            self.text_processor = getattr(lm, "text_processor", None)
        splits = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}.get(
            stage, SPLITS)
        for split in splits:
            if split in self.datasets:
                continue
            sk = Skipped()
            samples = self.load_split(split, sk)
            lim = self.limits.get(split)
            if lim is not None:
                samples = samples[: int(lim)]
            self.datasets[split] = self.make_dataset(samples)
            self.skipped[split] = sk
            if sk.total():
                print(f"[{type(self).__name__}] {sk.report(split)}", file=sys.stderr)
            if not samples:
                raise ValueError(f"{type(self).__name__}: split {split!r} has no samples")

    def teardown(self, stage: str | None = None) -> None:
        n = self.skip_counts()["load_time"]
        if n:
            print(f"[{type(self).__name__}] skipped {n} samples whose frames could not be decoded "
                  f"(on_bad_sample=skip; the warnings name them)", file=sys.stderr)
        self._write_skips()

    def load_time_skips(self) -> dict[str, list]:
        """{split: ids of the samples skipped at load time so far} (each sample once)."""
        out = {}
        for split, ds in self.datasets.items():
            bad = getattr(ds, "bad", None)
            if bad is not None:
                out[split] = [ds.samples[i]["id"] for i in range(len(ds.samples)) if bad[i]]
        return out

    def skip_counts(self) -> dict:
        """Setup-time skips per split and reason, plus the samples skipped at load time so far."""
        out = {s: dict(sk.counts) for s, sk in self.skipped.items()}
        out["load_time"] = sum(len(v) for v in self.load_time_skips().values())
        return out

    def _write_skips(self) -> None:
        """``<run_dir>/skips.json``: what was left out, per split and reason, and the ids skipped at load time."""
        trainer = self.trainer
        if trainer is None or not self.skipped or trainer.global_rank != 0:
            return
        record = {"on_bad_sample": self.on_bad_sample,
                  "setup": {s: {"counts": dict(sk.counts), "examples": dict(sk.examples)}
                            for s, sk in self.skipped.items()},
                  "load_time": self.load_time_skips()}
        if self.skipped_files:
            record["skipped_files"] = list(self.skipped_files)
        path = Path(trainer.default_root_dir) / "skips.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1, default=str) + "\n")

    def _dataloader(self, split: str, train: bool) -> DataLoader:
        if split not in self.datasets:
            self.setup({"train": "fit", "val": "validate", "test": "test"}[split])
        if self.text_processor is None:
            raise RuntimeError(
                f"{type(self).__name__} has no text processor: set `datamodule.text_processor = "
                f"model.text_processor` or attach it to a Trainer whose LightningModule has `text_processor`")
        g = torch.Generator()
        g.manual_seed(self.shuffle_seed())
        common = dict(
            batch_size=self.batch_size if train else (self.eval_batch_size or self.batch_size), generator=g,
            num_workers=self.num_workers, collate_fn=Collate(self.text_processor),
            persistent_workers=self.num_workers > 0, pin_memory=self.pin_memory,
            worker_init_fn=_worker_init if self.num_workers > 0 else None, drop_last=False,
        )
        ds = self.datasets[split]
        if not train:
            return DataLoader(ds, shuffle=False, **common)
        # the training order resumes mid-epoch (a checkpoint stores where it was); uninterrupted, it is
        # exactly DataLoader(shuffle=True, generator=g)'s order
        sampler = ResumableRandomSampler(ds, generator=g) if self.shuffle else ResumableSequentialSampler(ds)
        return ResumableDataLoader(ds, sampler=sampler, progress=self._train_batches_done, **common)

    def _train_batches_done(self) -> int:
        """Training batches of the current epoch already run (the one being checkpointed included)."""
        trainer = self.trainer
        if trainer is None:
            return 0
        return int(trainer.fit_loop.epoch_loop.batch_progress.current.processed)

    def shuffle_seed(self) -> int:
        """``seed`` if set, else the run's seed (``seed_everything`` sets ``PL_GLOBAL_SEED``), else 0:
        a sweep's seeds then vary the order of the training samples as well as the initialisation."""
        if self.seed is not None:
            return self.seed
        return int(os.environ.get("PL_GLOBAL_SEED", 0))

    def train_dataloader(self):
        return self._dataloader("train", True)

    def val_dataloader(self):
        return self._dataloader("val", False)

    def test_dataloader(self):
        return self._dataloader("test", False)

    def predict_dataloader(self):
        return self._dataloader("test", False)


def _expand(path, key: str) -> Path:
    """``~`` and ``$VARS`` expanded; an unset variable is an error naming it."""
    s = os.path.expandvars(os.path.expanduser(str(path)))
    if "$" in s:
        raise ValueError(f"{key}={path!r}: environment variable not set ({s!r})")
    return Path(s)


def check_files(samples: list[dict], on_bad_sample: str, skipped: Skipped, where: str) -> list[dict]:
    """Existence (and PNG header) of each sample's keyframe / video / frames."""
    out = []
    for s in samples:
        err = None
        for key in ("keyframe", "video"):
            p = s.get(key)
            if p is not None and not Path(p).is_file():
                err = ("missing_" + key, f"{where}: missing {key} {p} (annotation {s['id']!r})")
                break
        if err is None and s.get("keyframe") is not None:
            try:
                image_size(s["keyframe"])
            except OSError as e:
                err = ("unreadable_keyframe", f"{where}: unreadable keyframe {s['keyframe']} (annotation {s['id']!r}): {e}")
        if err is None and s.get("video") is None and not s.get("frames"):
            err = ("missing_video", f"{where}: no movie.* next to {s.get('keyframe')} (annotation {s['id']!r})")
        for p in s.get("frames") or []:
            if err is None and not Path(p).is_file():
                err = ("missing_frame", f"{where}: missing frame {p} (annotation {s['id']!r})")
        if err is not None:
            if on_bad_sample == "error":
                raise FrameError(err[1])
            skipped.add(*err)
            continue
        out.append(s)
    return out


SOURCE_FILE = "source.json"   # in a ROLISP folder built here: which raw file (size, sha256) and build settings


def raw_key(ann: Path, build: dict) -> dict:
    """What a built ROLISP folder depends on: the raw annotation file's size and content hash, and
    the build settings."""
    import hashlib

    h = hashlib.sha256()
    with open(ann, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return {"raw": ann.name, "size": ann.stat().st_size, "sha256": h.hexdigest(),
            "build": json.loads(json.dumps(build, default=str))}


def built_from_other(out: Path, key: dict) -> str | None:
    """Why the ROLISP folder ``out`` is stale (built here from another raw file or other build
    settings), or None: current, or not built here (no ``source.json``: official files, a folder
    built before the key was recorded), which is used as it is."""
    try:
        recorded = json.loads((out / SOURCE_FILE).read_text())
    except (OSError, ValueError):
        return None
    differ = [k for k in ("size", "sha256", "build") if recorded.get(k) != key[k]]
    return ", ".join(f"{k} differs" for k in differ) or None


def _check_generated_with(root: Path, cfg) -> None:
    """A synthetic benchmark already in ``root`` must be the one ``cfg`` asks for: reusing a folder
    generated with other settings (say 1,000 clips when 4,000 are asked for) would train on other
    data without a word."""
    from dataclasses import asdict

    recorded_file = root / "synthetic_config.json"
    if not recorded_file.is_file():
        return   # not generated by hilmd (e.g. the real DRAMA release): nothing to compare
    recorded = json.loads(recorded_file.read_text())
    defaults = asdict(type(cfg)())
    differ = [f"{k}: {recorded.get(k, defaults[k])!r} there, {v!r} asked for"
              for k, v in asdict(cfg).items() if recorded.get(k, defaults[k]) != v]
    if differ:
        raise ValueError(f"{root} holds a synthetic benchmark generated with other settings ({'; '.join(differ)}). "
                         f"Point data.init_args.drama_root at a new folder, or delete {root} to regenerate it.")


class DramaRolispDataModule(_ClipDataModule):
    """DRAMA-ROLISP (real or synthetic) for risk localization + intention / suggestion prediction.

    Args (the config keys of docs/architecture.md, ``data.init_args.*``):
        drama_root: raw DRAMA root (``integrated_output_v2.json``, ``combined/``), real or synthetic.
        rolisp_dir: folder with ``train.json`` / ``val.json`` / ``test.json``; built from
            ``drama_root`` when missing (default ``<drama_root>/rolisp``).
        synthetic: generator settings (``hilmd.data.synthetic.GenConfig`` fields: clips, seed, width,
            height, frames, ...); when set and ``drama_root`` has no annotation file, generated there.
        video_size, num_frames, hr_size, hr_frame, num_hr_frames: see ``hilmd.data.frames``.
        on_bad_sample: ``error`` | ``skip``.
        limit_train / limit_val / limit_test: keep the first N samples of a split.
        eval_batch_size: batch of the val / test / predict loaders (null: ``batch_size``).
        build: options of the builder (``intention_map``, ``suggestion_map``, ``paraphrases``, ``seed``).
    """

    def __init__(self, drama_root: str, rolisp_dir: str | None = None, synthetic: dict | None = None,
                 video_size: int = 224, num_frames: int = 5, hr_size: int = 1000, hr_frame: str = "last",
                 num_hr_frames: int = 1, batch_size: int = 8, num_workers: int = 0, on_bad_sample: str = "error",
                 limit_train: int | None = None, limit_val: int | None = None, limit_test: int | None = None,
                 prompt: str | None = None, seed: int | None = None, shuffle: bool = True, pin_memory: bool = False,
                 build: dict | None = None, cache_frames: bool = False, eval_batch_size: int | None = None):
        super().__init__(video_size, num_frames, hr_size, hr_frame, num_hr_frames, batch_size, num_workers,
                         on_bad_sample, limit_train, limit_val, limit_test, prompt, seed, shuffle, pin_memory,
                         cache_frames=cache_frames, eval_batch_size=eval_batch_size)
        self.drama_root = _expand(drama_root, "drama_root")
        self.rolisp_dir = _expand(rolisp_dir, "rolisp_dir") if rolisp_dir else self.drama_root / "rolisp"
        self.synthetic = dict(synthetic) if synthetic else None
        self.build = dict(build or {})

    def prepare_data(self) -> None:
        root = self.drama_root
        ann = root / "integrated_output_v2.json"
        lock = root.parent / f".{root.name}.lock"
        cfg = None
        if self.synthetic is not None:
            from hilmd.data.synthetic import GenConfig

            cfg = GenConfig.from_settings(self.synthetic, "data.init_args.synthetic")
            if ann.is_file():
                _check_generated_with(root, cfg)
        if not ann.is_file():
            if cfg is None:
                raise FileNotFoundError(
                    f"{ann} does not exist: point drama_root at the DRAMA release, or set `synthetic` "
                    f"to generate the synthetic benchmark there")
            from hilmd.data.synthetic import generate

            with file_lock(lock):
                if not ann.is_file():
                    info = generate(root, cfg)
                    print(f"[DramaRolispDataModule] generated {info['clips']} synthetic clips in {root} "
                          f"({info['seconds']} s, {info['mb']} MB)", file=sys.stderr)
        out = self.rolisp_dir
        key = raw_key(ann, self.build)

        def current() -> bool:
            return all((out / f"{s}.json").is_file() for s in SPLITS) and not built_from_other(out, key)

        if current():
            return
        with file_lock(out.parent / f".{out.name}.lock"):
            if current():
                return
            stale = built_from_other(out, key)
            if stale:
                print(f"[DramaRolispDataModule] {out} was built from another {ann.name} "
                      f"({stale}): rebuilding it", file=sys.stderr)
            tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
            if tmp.exists():
                shutil.rmtree(tmp)
            build_rolisp(root, tmp, **self.build, log=lambda m: print(m, file=sys.stderr))
            (tmp / SOURCE_FILE).write_text(json.dumps(key, indent=1) + "\n")
            if out.exists():  # a partial folder (some splits) or a stale one: replace what was built
                for p in tmp.iterdir():
                    if stale or not (out / p.name).exists() or p.name == SOURCE_FILE:
                        p.replace(out / p.name)
                shutil.rmtree(tmp)
            else:
                tmp.rename(out)

    def setup(self, stage: str | None = None) -> None:
        if not all((self.rolisp_dir / f"{s}.json").is_file() for s in SPLITS):
            self.prepare_data()
        super().setup(stage)

    def load_split(self, split: str, skipped: Skipped) -> list[dict]:
        path = self.rolisp_dir / f"{split}.json"
        anns = load_rolisp(path, self.on_bad_sample, skipped)
        combined = self.drama_root / "combined"
        samples = []
        for a in anns:
            try:   # image_id is "/<seq>/<frame>/frame_<frame>.png", under combined/
                kf = path_inside(combined, a["image_id"].lstrip("/"), "image_id")
            except ValueError as e:
                msg = f"{path}: annotation id {a['id']!r}: {e}"
                if self.on_bad_sample == "error":
                    raise RolispFormatError(msg) from e
                skipped.add("path_outside_root", msg)
                continue
            samples.append({"id": a["id"], "image_id": a["image_id"], "caption": a["caption"],
                            "box": [float(v) for v in a["boxes"]], "keyframe": kf, "video": find_video(kf.parent)})
        return check_files(samples, self.on_bad_sample, skipped, str(path))
