"""A deterministic built-in tokenizer for smoke / tiny LLMs (used when ``llm.tokenizer`` is null).

A byte-level BPE trained *in code*, in well under a second, on a fixed corpus: the ROLISP closed
language (the risk-sentence words, the intention and suggestion phrases, object / colour / motion
words, digits and punctuation, the prompt). Byte-level means every string encodes (nothing is
unknown) and decoding is exact; the merges learnt from the corpus make most ROLISP words a single
token, so answers stay short. The same corpus and settings always give the same vocabulary.
"""

from __future__ import annotations

from functools import lru_cache

_WORDS = """
the a an of in on at to from with and or is are it its there theres they their his her he
ego car vehicle vehicles lane lanes road street intersection crosswalk sidewalk side left right
front ahead behind middle near next beside toward towards away across into onto over under
between through around along alongside opposite oncoming adjacent upcoming parked stopped
standing waiting walking crossing moving turning merging cutting slowing stopping accelerating
driving riding cycling pushing carrying holding pulling loading unloading exiting entering
changing starting started began begin remain remains cautious careful care carefully
pedestrian pedestrians person people man men woman women child children cyclist bicycle bike
motorcycle scooter truck trucks van minivan sedan hatchback suv midsuv bus taxi pickup trailer
cone cones traffic light lights sign stopsign signal pole barrier construction work worker
object risk important identified because due congestion lead leading first last
white black red blue green gray grey silver yellow orange brown pink purple beige dark light
shirt tshirt pants jacket coat dress skirt shorts backpack bag handbag umbrella helmet cap hat
small large big tall short far close slowly quickly fast slow speed limit
may will should must need needs please kindly halt stop yield give way go move straight turn
track keep follow proceed continue drive slow down maintain distance stay lane change
motion motions suggestion suggestions intention intentions predict which highest then for
location image human assistant what where who how why object objects
"""

_SENTENCES = [
    "Which object is at the highest risk? Then predict the motions and suggestions for the ego-car.",
    "###Human: <Img></Img> ###Assistant:",
    "The ego car may move straight ahead. Please need to halt.",
    "The ego car may turn left. Please kindly give way.",
    "The ego car may turn right. Please remain cautious.",
    "Please track the vehicle in front. Please slow down. Please navigate around it.",
    "There is a pedestrian crossing the road in front of the ego car.",
    "The location is at [0.465, 0.495, 0.490, 0.614].",
    "0 1 2 3 4 5 6 7 8 9 0.0 0.1 0.2 0.3 0.4 0.5 0.6 0.7 0.8 0.9 1.0 , . ? ! : ; - ' \" ( ) [ ]",
]

SPECIAL = {"unk_token": "<unk>", "pad_token": "<pad>", "bos_token": "<s>", "eos_token": "</s>"}


@lru_cache(maxsize=4)
def _build_json(vocab_size: int) -> str:
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers

    tok = Tokenizer(models.BPE(unk_token=SPECIAL["unk_token"]))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size, min_frequency=1, show_progress=False,
        special_tokens=[SPECIAL["unk_token"], SPECIAL["pad_token"], SPECIAL["bos_token"], SPECIAL["eos_token"]],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
    )
    words = _WORDS.split()
    corpus = _SENTENCES + [" ".join(words[i : i + 12]) for i in range(0, len(words), 12)]
    corpus += [f" {w}" for w in words] + [w.capitalize() for w in words]
    tok.train_from_iterator(corpus, trainer=trainer)
    bos = SPECIAL["bos_token"]
    tok.post_processor = processors.TemplateProcessing(
        single=f"{bos} $A", pair=f"{bos} $A {bos} $B", special_tokens=[(bos, tok.token_to_id(bos))]
    )
    return tok.to_str()


def builtin_tokenizer(vocab_size: int = 1024):
    """A fresh ``PreTrainedTokenizerFast`` (fresh because TextProcessor adds tokens to it)."""
    from tokenizers import Tokenizer
    from transformers import PreTrainedTokenizerFast

    return PreTrainedTokenizerFast(tokenizer_object=Tokenizer.from_str(_build_json(vocab_size)), **SPECIAL)
