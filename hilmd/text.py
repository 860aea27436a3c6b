"""Text side of a sample: prompt template, visual placeholders, the answer mask, boxes as text.

The LLM sees ``[Z_v, Z_t]`` (paper Section 3.3): the visual tokens, then the instruction, then the
answer. We write the prompt with one placeholder token per visual token; the model scatters the
projected visual features into exactly those positions and checks that the counts agree.

Two of the paper's detector ablations write the box into the answer itself:

* ``llm_numeric`` (Shikra style, Table qdh "LLM", Table position "Numerical"):
  ``"... Please kindly give way. The location is at [0.465, 0.495, 0.490, 0.614]."``
* ``llm_vocab`` (VisionLLM style, Table position "Vocab."): the four coordinates as extra
  vocabulary ``<bin_0> ... <bin_{K-1}>``, whose new embeddings train.

Both are parsed back at inference by :meth:`BoxText.parse`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import torch

DEFAULT_PROMPT = (
    "Which object is at the highest risk? Then predict the motions and suggestions for the ego-car."
)
# MiniGPT-4's conversation template, with the visual placeholders where it puts <ImageHere>.
DEFAULT_TEMPLATE = "###Human: <Img>{image}</Img> {prompt} ###Assistant: "
IMAGE_TOKEN = "<image>"
IGNORE_INDEX = -100


@dataclass(frozen=True)
class ChatTemplate:
    """A base's prompt format: ``text`` with ``{image}`` (the visual placeholders) and ``{prompt}``,
    followed by the answer, which ends with the token ``answer_end`` (None: the tokenizer's eos).
    That token closes every supervised answer, stops generation, and is where
    ``detector.token: answer_end`` reads H."""

    text: str
    answer_end: str | None = None


# ``prompt.template`` names one of these, or is a format string itself (its answer ends with the eos).
CHAT_TEMPLATES: dict[str, ChatTemplate] = {
    "minigpt4": ChatTemplate(DEFAULT_TEMPLATE),
    # LLaVA-1.5 (llava-1.5-7b-hf's prompt format): "USER: <image>\n{prompt} ASSISTANT:", the answer
    # after a space (the Llama tokenizer's word prefix) and closed by </s>, as LLaVA-1.5 was tuned.
    # Compared on 2026-12-24 with the release's chat_template.json: one user turn of an image and a text,
    # with add_generation_prompt, renders to this same string (its assistant turns add no </s>: the
    # tuning's separator, which this keeps, closes the answer).
    "llava15": ChatTemplate("USER: {image}\n{prompt} ASSISTANT:", answer_end="</s>"),
    # Qwen2.5-VL-Instruct's chat format (its default system turn; the clip first in the user turn,
    # between <|vision_start|> and <|vision_end|>); the answer is closed by <|im_end|>.
    "qwen2_5_vl": ChatTemplate("<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\n"
                               "<|vision_start|>{image}<|vision_end|>{prompt}<|im_end|>\n<|im_start|>assistant\n",
                               answer_end="<|im_end|>"),
}


def chat_template(template: str) -> ChatTemplate:
    """``prompt.template``: a name of ``CHAT_TEMPLATES`` or a format string with {image} and {prompt}."""
    if template in CHAT_TEMPLATES:
        return CHAT_TEMPLATES[template]
    if "{image}" not in template or "{prompt}" not in template:
        raise ValueError(f"prompt.template must name a chat template ({' | '.join(CHAT_TEMPLATES)}) or contain "
                         f"{{image}} and {{prompt}}: {template!r}")
    return ChatTemplate(template)

_NUM = r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?"


class BoxText:
    """Boxes written as numbers in the answer (Shikra): ``The location is at [x1, y1, x2, y2].``"""

    kind = "numeric"
    prefix = "The location is at"
    _pattern = re.compile(
        r"\s*the location is at\s*\[\s*(" + _NUM + r")\s*,\s*(" + _NUM + r")\s*,\s*(" + _NUM + r")\s*,\s*("
        + _NUM + r")\s*\]\s*\.?",
        re.IGNORECASE,
    )

    def extra_tokens(self) -> list[str]:
        return []

    def format(self, box: Sequence[float]) -> str:
        x1, y1, x2, y2 = (min(max(float(v), 0.0), 1.0) for v in box)
        return f"{self.prefix} [{x1:.3f}, {y1:.3f}, {x2:.3f}, {y2:.3f}]."

    def append(self, caption: str, box: Sequence[float]) -> str:
        return f"{caption.rstrip()} {self.format(box)}"

    def parse(self, text: str) -> tuple[str, list[float] | None]:
        """Split a generated answer into (caption without the box sentence, box or None)."""
        m = self._pattern.search(text)
        if m is None:
            return text.strip(), None
        box = _sanitize([float(g) for g in m.groups()])
        caption = (text[: m.start()] + text[m.end() :]).strip()
        return caption, box


class BinBoxText(BoxText):
    """Boxes as extra vocabulary (VisionLLM): ``The location is at <bin_465><bin_495>...``.

    Coordinate ``v`` in [0, 1] maps to bin ``round(v * (K - 1))``; a bin maps back to its centre.
    """

    kind = "vocab"

    def __init__(self, num_bins: int = 1000):
        if num_bins < 2:
            raise ValueError(f"num_bins must be >= 2, got {num_bins}")
        self.num_bins = num_bins
        self._pattern = re.compile(
            r"\s*the location is at\s*" + r"\s*".join([r"<bin_(\d+)>"] * 4) + r"\s*\.?", re.IGNORECASE
        )

    def extra_tokens(self) -> list[str]:
        return [f"<bin_{k}>" for k in range(self.num_bins)]

    def format(self, box: Sequence[float]) -> str:
        k = self.num_bins - 1
        bins = [round(min(max(float(v), 0.0), 1.0) * k) for v in box]
        return f"{self.prefix} " + "".join(f"<bin_{b}>" for b in bins) + "."

    def parse(self, text: str) -> tuple[str, list[float] | None]:
        m = self._pattern.search(text)
        if m is None:
            return text.strip(), None
        k = self.num_bins - 1
        bins = [min(int(g), k) for g in m.groups()]
        box = _sanitize([b / k for b in bins])
        caption = (text[: m.start()] + text[m.end() :]).strip()
        return caption, box


def _sanitize(box: list[float]) -> list[float]:
    """Clip to [0, 1] and order the corners, so that a parsed box is always a valid xyxy box."""
    x1, y1, x2, y2 = (min(max(v, 0.0), 1.0) for v in box)
    return [min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)]


@dataclass
class Encoded:
    input_ids: list[int]
    labels: list[int]
    prompt_ids: list[int]


class TextProcessor:
    """Turns (prompt, answer, box) into LLM tokens with the answer mask; decodes generations.

    ``tokenizer`` is a Hugging Face tokenizer; the placeholder token (and, for ``llm_vocab``, the
    bin tokens) are added to it here, and the model resizes its embeddings to ``len(tokenizer)``.
    The object is picklable, so DataLoader workers can collate with it.
    """

    def __init__(
        self,
        tokenizer,
        num_visual_tokens: int,
        prompt: str = DEFAULT_PROMPT,
        template: str = DEFAULT_TEMPLATE,
        box_text: BoxText | None = None,
        max_answer_tokens: int | None = None,
    ):
        if num_visual_tokens < 1:
            raise ValueError(f"num_visual_tokens must be >= 1, got {num_visual_tokens}")
        chat = chat_template(template)
        self.tokenizer = tokenizer
        self.num_visual_tokens = num_visual_tokens
        self.prompt = prompt
        self.template = chat.text
        self.box_text = box_text
        self.max_answer_tokens = max_answer_tokens
        extra = [IMAGE_TOKEN] + (box_text.extra_tokens() if box_text else [])
        missing = [t for t in extra if t not in tokenizer.get_vocab()]
        if missing:
            tokenizer.add_special_tokens({"additional_special_tokens": missing}, replace_extra_special_tokens=False)
        self.image_token_id = tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
        if tokenizer.pad_token_id is None:
            if tokenizer.eos_token_id is None:
                raise ValueError("the tokenizer has neither a pad nor an eos token")
            tokenizer.pad_token = tokenizer.eos_token
        if tokenizer.eos_token_id is None:
            raise ValueError("the tokenizer has no eos token: generation could never stop")
        self.pad_token_id = tokenizer.pad_token_id
        # the token that ends the answer under the chat template (appended in training, stops generation)
        self.eos_token_id = tokenizer.eos_token_id
        if chat.answer_end is not None:
            end = tokenizer.convert_tokens_to_ids(chat.answer_end)
            if end is None or end == tokenizer.unk_token_id or chat.answer_end not in tokenizer.get_vocab():
                raise ValueError(f"chat template {template!r}: its answer ends with {chat.answer_end!r}, which is no "
                                 "token of this tokenizer")
            self.eos_token_id = end
        self._prompt_cache: dict[str, list[int]] = {}

    # -- encoding ---------------------------------------------------------------------------
    def prompt_ids(self, prompt: str | None = None) -> list[int]:
        prompt = self.prompt if prompt is None else prompt
        ids = self._prompt_cache.get(prompt)
        if ids is None:
            text = self.template.format(image=IMAGE_TOKEN * self.num_visual_tokens, prompt=prompt)
            ids = list(self.tokenizer(text, add_special_tokens=True)["input_ids"])
            n = sum(1 for i in ids if i == self.image_token_id)
            if n != self.num_visual_tokens:
                raise ValueError(
                    f"the prompt holds {n} visual placeholders, the model makes {self.num_visual_tokens} "
                    f"visual tokens (template {self.template!r})"
                )
            self._prompt_cache[prompt] = ids
        return ids

    def answer_text(self, answer: str, box: Sequence[float] | None = None) -> str:
        # A sample without a box (trajectory QA, prediction on new clips) has no box sentence.
        if self.box_text is not None and box is not None:
            return self.box_text.append(answer, box)
        return answer

    def encode(self, answer: str, box: Sequence[float] | None = None, prompt: str | None = None) -> Encoded:
        p_ids = self.prompt_ids(prompt)
        text = self.answer_text(answer, box)
        a_ids = list(self.tokenizer(text, add_special_tokens=False)["input_ids"])
        if not a_ids:
            raise ValueError(f"the answer {answer!r} tokenizes to nothing: its label mask would be empty")
        if self.image_token_id in a_ids:
            raise ValueError(f"the answer {answer!r} contains the visual placeholder {IMAGE_TOKEN}")
        if self.max_answer_tokens is not None and len(a_ids) + 1 > self.max_answer_tokens:
            raise ValueError(
                f"the answer {answer!r} has {len(a_ids) + 1} tokens, over max_answer_tokens={self.max_answer_tokens}"
            )
        a_ids = a_ids + [self.eos_token_id]
        return Encoded(
            input_ids=p_ids + a_ids, labels=[IGNORE_INDEX] * len(p_ids) + a_ids, prompt_ids=p_ids
        )

    def __call__(
        self,
        answers: Sequence[str],
        boxes: Sequence[Sequence[float] | None] | torch.Tensor | None = None,
        prompts: Sequence[str | None] | None = None,
    ) -> dict[str, torch.Tensor]:
        """Encode a batch. Returns right-padded training tensors and left-padded prompts."""
        n = len(answers)
        if n == 0:
            raise ValueError("empty batch")
        boxes = [None] * n if boxes is None else [None if b is None else [float(v) for v in b] for b in boxes]
        prompts = [None] * n if prompts is None else list(prompts)
        enc = [self.encode(a, b, p) for a, b, p in zip(answers, boxes, prompts, strict=True)]
        t = max(len(e.input_ids) for e in enc)
        tp = max(len(e.prompt_ids) for e in enc)
        input_ids = torch.full((n, t), self.pad_token_id, dtype=torch.long)
        labels = torch.full((n, t), IGNORE_INDEX, dtype=torch.long)
        attn = torch.zeros((n, t), dtype=torch.long)
        gen_ids = torch.full((n, tp), self.pad_token_id, dtype=torch.long)
        gen_attn = torch.zeros((n, tp), dtype=torch.long)
        for i, e in enumerate(enc):
            k = len(e.input_ids)
            input_ids[i, :k] = torch.tensor(e.input_ids)
            labels[i, :k] = torch.tensor(e.labels)
            attn[i, :k] = 1
            kp = len(e.prompt_ids)
            gen_ids[i, tp - kp :] = torch.tensor(e.prompt_ids)
            gen_attn[i, tp - kp :] = 1
        return {
            "input_ids": input_ids,
            "attention_mask": attn,
            "labels": labels,
            "gen_input_ids": gen_ids,
            "gen_attention_mask": gen_attn,
        }

    def box_tokens(self) -> int:
        """Tokens the box sentence adds to an answer (0 when a detector head gives the box). Its
        length is the same for every box: 3 decimals a coordinate, or one bin token each."""
        if self.box_text is None:
            return 0
        plain = self.tokenizer("the ego car may move straight ahead.", add_special_tokens=False)["input_ids"]
        boxed = self.tokenizer(self.box_text.append("the ego car may move straight ahead.", [0.123, 0.456, 0.789, 1.0]),
                               add_special_tokens=False)["input_ids"]
        return len(boxed) - len(plain)

    # -- decoding ---------------------------------------------------------------------------
    def decode(self, token_ids: Sequence[int] | torch.Tensor) -> tuple[str, list[float] | None]:
        """Decode generated answer tokens (after the prompt) into (caption, box or None).

        Stops at the first eos; bin tokens are kept so that ``llm_vocab`` boxes parse back.
        """
        ids = [int(i) for i in token_ids]
        if self.eos_token_id in ids:
            ids = ids[: ids.index(self.eos_token_id)]
        ids = [i for i in ids if i not in (self.pad_token_id, self.image_token_id)]
        text = self.tokenizer.decode(ids, skip_special_tokens=False)
        for tok in (self.tokenizer.bos_token, self.tokenizer.eos_token, self.tokenizer.pad_token):
            if tok:
                text = text.replace(tok, "")
        text = " ".join(text.split())
        if self.box_text is None:
            return text, None
        return self.box_text.parse(text)


def check_labels(labels: torch.Tensor, input_ids: torch.Tensor, image_token_id: int) -> None:
    """The model's guard on a batch: every row supervises at least one token, never a placeholder."""
    if labels.is_meta:  # a batch of shapes only (hilmd.profiling.meta): no values to check
        return
    supervised = labels != IGNORE_INDEX
    empty = (~supervised.any(dim=1)).nonzero().flatten().tolist()
    if empty:
        raise ValueError(f"empty label mask for batch rows {empty}: no answer token is supervised")
    if (supervised & (input_ids == image_token_id)).any():
        raise ValueError("the label mask covers visual placeholder tokens: labels and input_ids are misaligned")
    if not torch.equal(labels[supervised], input_ids[supervised]):
        raise ValueError("labels differ from input_ids on supervised positions: the mask is misaligned")
