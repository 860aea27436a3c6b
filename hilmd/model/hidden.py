"""H, the detector's query: the LLM's last-layer hidden state at the token ``detector.token`` names.

One place reads H, for the three ways ``HiLMD`` has the states at hand:

* ``teacher_forced``: the training / evaluation pass over prompt + reference answer (``labels`` mark
  the answer's tokens);
* ``from_decoding``: greedy / sampled decoding, from the states decoding itself computed (one more
  one-token step on its KV cache for the answers that end in the last decoded column);
* ``after_generation``: beam search, whose decoding states belong to other beams: prompt and the
  chosen answer once more through the LLM.

Each path hands the strategy the same three things -- last-layer states B x T x D, the mask of the
answer's positions B x T and the prompt's last position B -- and the strategy (``TOKENS``, one
entry per ``detector.token``) picks H from them:

* ``answer_end``: the answer's final token (its eos; the last token where ``max_new_tokens`` cut),
  the paper's "last token" (H has read the whole description);
* ``answer_mean`` (not in the paper): the mean over the answer's tokens (eos included);
* ``prompt_end``: the last prompt token (independent of the answer: training and inference see the
  same H).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from .registry import Registry


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of x (B x T x D) over the positions where mask (B x T) is true."""
    m = mask.to(x.dtype)[..., None]
    return (x * m).sum(dim=1) / m.sum(dim=1).clamp(min=1)


def _rows(x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    return x[torch.arange(len(pos), device=pos.device), pos]


def _last_answer_position(answer: torch.Tensor, prompt_end: torch.Tensor) -> torch.Tensor:
    """The last answer position of each row (a row without one: its prompt's last position)."""
    idx = torch.arange(answer.shape[1], device=answer.device).expand_as(answer)
    return torch.where(answer.any(dim=1), torch.where(answer, idx, -1).max(dim=1).values, prompt_end)


@dataclass(frozen=True)
class TokenReader:
    """One ``detector.token``: ``read(hidden B x T x D, answer B x T, prompt_end B) -> H (B x D)``.
    ``needs_answer``: whether it reads the answer's states (false: the paths skip computing them)."""

    read: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
    needs_answer: bool = True


TOKENS: Registry[TokenReader] = Registry("detector.token", TokenReader)
TOKENS.register("answer_end", TokenReader(lambda hidden, answer, prompt_end: _rows(
    hidden, _last_answer_position(answer, prompt_end))))
TOKENS.register("answer_mean", TokenReader(lambda hidden, answer, prompt_end: masked_mean(hidden, answer)))
TOKENS.register("prompt_end", TokenReader(lambda hidden, answer, prompt_end: _rows(hidden, prompt_end),
                                          needs_answer=False))


class HiddenReader:
    """H at ``token`` (a ``TOKENS`` name) in each of the three passes (module docstring)."""

    def __init__(self, token: str):
        self.token = token
        self.strategy = TOKENS.get(token)

    def teacher_forced(self, hidden: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """hidden: B x T x D (last layer); labels: B x T, -100 outside the answer."""
        answer = labels != -100
        idx = torch.arange(labels.shape[1], device=labels.device).expand_as(labels)
        prompt_end = torch.where(answer, idx, labels.shape[1]).min(dim=1).values - 1
        return self.strategy.read(hidden, answer, prompt_end)

    def from_decoding(self, llm, out, states: list[torch.Tensor], attn: torch.Tensor,
                      lengths: list[int]) -> torch.Tensor:
        """From the last-layer states greedy / sampled decoding computed.

        ``states[0]`` is the prompt's last state (the prompt is left-padded), ``states[k]`` (k >= 1)
        the state of generated token k - 1, fed back to produce token k (both B x D). The last
        generated column is never fed back (decoding stops after it), so the rows whose answer ends
        there -- the eos of the longest answer(s), or the last token where ``max_new_tokens`` cut --
        have no state yet: one more one-token step on the decoding's KV cache computes it (instead
        of a second pass over prompt and answer). Positions follow generation's own (the attention
        mask's cumulative sum), as the teacher-forced pass does, so H is the state training reads, up
        to float round-off."""
        gen = out.sequences
        b, n_gen = gen.shape
        if len(states) != n_gen:
            raise RuntimeError(f"decoding produced {n_gen} tokens but its output head ran {len(states)} times")
        if not self.strategy.needs_answer or max(lengths) == 0:
            return states[0]
        mask = torch.cat([attn, attn.new_ones(b, n_gen)], dim=1)
        position = mask.long().sum(dim=1, keepdim=True) - 1
        last = llm.model(inputs_embeds=llm.embed(gen[:, -1:]), attention_mask=mask, position_ids=position,
                         cache=out.cache, use_cache=True, output_hidden_states=True,
                         return_dict=True).hidden_states[-1][:, -1]
        answer_states = torch.stack(states[1:] + [last], dim=1)   # B x n_gen x D
        lengths_t = torch.tensor(lengths, device=answer_states.device)
        answer = torch.arange(n_gen, device=answer_states.device)[None] < lengths_t[:, None]
        return self.strategy.read(answer_states, answer, torch.zeros_like(lengths_t))

    def after_generation(self, llm, pad_token_id: int, emb: torch.Tensor, attn: torch.Tensor,
                         gen: torch.Tensor, lengths: list[int]) -> torch.Tensor:
        """Prompt (``emb``, left-padded) and the generated answers (``gen``, their ``lengths``) once
        more through the LLM; H read at the same place as in training."""
        b, tp_len = emb.shape[:2]
        prompt_end = torch.full((b,), tp_len - 1, device=emb.device)
        if not self.strategy.needs_answer or max(lengths) == 0:   # no answer states: the prompt's last one
            return _rows(llm(emb, attn).hidden_states[-1], prompt_end)
        gen_ids = gen[:, : max(lengths)].clone()
        gen_mask = torch.zeros_like(gen_ids, dtype=attn.dtype)
        for i, n in enumerate(lengths):
            gen_mask[i, :n] = 1
        gen_ids[gen_mask == 0] = pad_token_id
        full = torch.cat([emb, llm.embed(gen_ids).to(emb.dtype)], dim=1)
        hidden = llm(full, torch.cat([attn, gen_mask], dim=1)).hidden_states[-1]
        answer = torch.cat([torch.zeros_like(attn), gen_mask], dim=1).bool()
        return self.strategy.read(hidden, answer, prompt_end)
