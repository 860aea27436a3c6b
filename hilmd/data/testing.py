"""Small helpers for tests and scripts: a tiny word-level tokenizer and its TextProcessor."""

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
