"""Small helpers for tests and scripts: a tiny word-level tokenizer and its TextProcessor, and the
unshuffled train / val batches of a DRAMA-layout benchmark (for the benchmarks' own training loops)."""

from __future__ import annotations

import re

from hilmd.text import TextProcessor

_BASE = ("###Human: ###Assistant: <Img> </Img> there is the ego car may move please . , ( ) [ ] "
         "which object at highest risk then predict motions and suggestions for").split()


def tiny_tokenizer(extra_text: str = ""):
    """A word-level PreTrainedTokenizerFast (whitespace split) covering ``extra_text``'s words."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    words = list(dict.fromkeys(_BASE + re.findall(r"\S+", extra_text)))
    vocab = {w: i for i, w in enumerate(["<unk>", "<pad>", "<s>", "</s>"] + words)}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    return PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", pad_token="<pad>",
                                   bos_token="<s>", eos_token="</s>")


def tiny_text_processor(num_visual_tokens: int = 4, extra_text: str = "", **kw) -> TextProcessor:
    return TextProcessor(tiny_tokenizer(extra_text), num_visual_tokens=num_visual_tokens, **kw)


def split_loaders(root: str, splits=("train", "val"), batch_size: int = 64, **datamodule_kwargs) -> dict:
    """{split: DataLoader} of a ``DramaRolispDataModule`` on ``root`` in file order (no shuffle, one
    worker), its text side from ``tiny_text_processor`` (the batches' captions are kept as text)."""
    from hilmd.data.datamodule import DramaRolispDataModule

    dm = DramaRolispDataModule(root, batch_size=batch_size, num_workers=1, shuffle=False, **datamodule_kwargs)
    dm.text_processor = tiny_text_processor()
    dm.setup("fit")
    make = {"train": dm.train_dataloader, "val": dm.val_dataloader}
    return {split: make[split]() for split in splits}
