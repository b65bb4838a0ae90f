"""Tiny Llama-style models for tests and CPU use, built offline from world text.

    agents tiny-model --out runs/tiny-model --episodes 32 --hidden 128 --layers 4

Trains a byte-level BPE tokenizer on world renderings (decodes back exactly), wraps it with pad / eos
tokens and a chat template that marks the assistant's turns for loss masks, and saves a randomly
initialised LlamaForCausalLM with `save_pretrained`, loadable with `AutoModelForCausalLM` and no network.
"""

from __future__ import annotations

import os

import jax

CHAT_TEMPLATE = (
    "{% for m in messages %}"
    "{% if m['role'] == 'assistant' %}<|im_start|>assistant\n{% generation %}{{ m['content'] }}<|im_end|>"
    "{% endgeneration %}\n"
    "{% else %}<|im_start|>{{ m['role'] }}\n{{ m['content'] }}<|im_end|>\n{% endif %}"
    "{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
SPECIAL = ["<|pad|>", "<|endoftext|>", "<|im_start|>", "<|im_end|>"]


def world_corpus(episodes: int = 32, rounds: int = 30, split: str = "train") -> list[str]:
    """Renderings (both styles) of heuristic episodes: text the tokenizer and pretraining see."""
    from jaxworld.policies.heuristic import heuristic_policy
    from jaxworld import dynamics
    from jaxworld import episodes as E
    from jaxworld import types as T
    from jaxworld.text import render as R
    from jaxworld.text.round import render_round

    params = T.Params()
    state = jax.jit(jax.vmap(lambda s: dynamics.reset(s, params)))(E.specs(E.split_ids(split, episodes)))
    sud = jax.jit(jax.vmap(lambda s: dynamics.step_until_decision(s, heuristic_policy(None, s, params), params)))
    texts = []
    for i in range(rounds):
        style = R.STYLES[i % 2]
        _, prompts = render_round(state, params, style)
        texts += [p.text for p in prompts]
        texts += [o.line() for p in prompts for o in p.menu]
        state = sud(state)
    return texts


def build_tokenizer(texts: list[str], vocab_size: int = 2048):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=SPECIAL,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tok.train_from_iterator(texts + ["Thought: Law Action: send a message: "], trainer)
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<|pad|>", eos_token="<|endoftext|>",
                                   bos_token=None, additional_special_tokens=["<|im_start|>", "<|im_end|>"])
    fast.chat_template = CHAT_TEMPLATE
    fast.padding_side = "left"
    return fast


def build_model(tokenizer, hidden: int = 128, layers: int = 4, heads: int = 4, max_positions: int = 2048,
                seed: int = 0):
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(seed)
    config = LlamaConfig(
        vocab_size=len(tokenizer), hidden_size=hidden, intermediate_size=hidden * 2, num_hidden_layers=layers,
        num_attention_heads=heads, num_key_value_heads=heads, max_position_embeddings=max_positions,
        pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id, bos_token_id=None,
        tie_word_embeddings=True,
    )
    model = LlamaForCausalLM(config)
    # Stop at the end of the sequence and at the end of an assistant turn.
    model.generation_config.eos_token_id = [tokenizer.eos_token_id, tokenizer.convert_tokens_to_ids("<|im_end|>")]
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    return model


def make_tiny_model(out: str, episodes: int = 32, rounds: int = 30, vocab_size: int = 2048, hidden: int = 128,
                    layers: int = 4, seed: int = 0, extra_texts: tuple[str, ...] = ()) -> str:
    """Build and save tokenizer + model under `out`; returns `out`. `extra_texts` join the tokenizer's
    corpus (e.g. the law texts a law-guided planner reads, so that they cost few tokens)."""
    texts = world_corpus(episodes, rounds) + list(extra_texts)
    tokenizer = build_tokenizer(texts, vocab_size)
    model = build_model(tokenizer, hidden, layers, seed=seed)
    os.makedirs(out, exist_ok=True)
    tokenizer.save_pretrained(out)
    model.save_pretrained(out)
    with open(os.path.join(out, "corpus.txt"), "w") as f:
        f.write("\n\n".join(texts))
    return out
