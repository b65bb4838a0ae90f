"""Supervised fine-tuning on law-citing data: LoRA through peft (or full fine-tuning), loss on the
assistant's turn only, its end token included.

The adapter is saved with `save_pretrained` so that vLLM can serve it (`--lora-modules name=path`, with
`--max-lora-rank` at least the adapter's rank), and as a merged model on request.
"""

from __future__ import annotations

import json
import os

import pydantic

from jaxworld.config import Section

IGNORE = -100


class SFTSettings(Section):
    """How to fine-tune (the `sft` section of a pipeline config); the model may come from a backbone."""

    model: str | None = None
    lora: bool = True
    rank: int = pydantic.Field(8, ge=1)
    alpha: int = pydantic.Field(16, ge=1)
    dropout: float = pydantic.Field(0.0, ge=0.0, lt=1.0)
    target_modules: tuple[str, ...] = ("q_proj", "k_proj", "v_proj", "o_proj")
    # A LoRA on a barely trained base cannot move tied, frozen embeddings far: train the final norm too.
    modules_to_save: tuple[str, ...] = ("norm",)
    epochs: float = pydantic.Field(1.0, gt=0)
    batch_size: int = pydantic.Field(8, ge=1)
    learning_rate: float = pydantic.Field(2e-4, gt=0)
    max_length: int = pydantic.Field(2048, ge=8)
    seed: int = 0
    merge: bool = False
    max_steps: int = pydantic.Field(-1, ge=-1)  # -1: as many as the epochs give
    # > 0: also learn the prompt text, with this weight on its mean token loss next to the answer's. A model
    # trained from scratch learns to read its observations much sooner this way (behaviour cloning).
    prompt_loss_weight: float = pydantic.Field(0.0, ge=0.0)


class SFTConfig(SFTSettings):
    """One fine-tuning run: the settings, the model to start from, the data and the output folder."""

    model: str
    data: str
    output: str


def tokenize_example(tokenizer, messages: list[dict], max_length: int) -> dict:
    """input_ids and labels with everything but the assistant's answer (and its end token) masked."""
    enc = tokenizer.apply_chat_template(messages, tokenize=True, return_dict=True,
                                        return_assistant_tokens_mask=True)
    ids = list(enc["input_ids"])
    mask = list(enc.get("assistant_masks") or [])
    if not any(mask):
        # A template without generation markers: mask the prompt by its length instead.
        prefix = tokenizer.apply_chat_template(messages[:-1], tokenize=True, add_generation_prompt=True,
                                               return_dict=True)["input_ids"]
        mask = [0] * len(prefix) + [1] * (len(ids) - len(prefix))
    if not any(mask):
        raise ValueError("the loss mask is empty: the chat template marks no assistant tokens")
    labels = [t if m else IGNORE for t, m in zip(ids, mask)]
    return {"input_ids": ids[-max_length:], "labels": labels[-max_length:]}


def _weighted_loss(logits, input_ids, labels, attention_mask, prompt_weight: float):
    """Mean next-token loss on the answer plus `prompt_weight` times the mean loss on the prompt."""
    import torch
    import torch.nn.functional as F

    logits, targets = logits[:, :-1].float(), input_ids[:, 1:]
    answer = labels[:, 1:] != IGNORE
    prompt = (attention_mask[:, 1:] == 1) & ~answer
    ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), targets.reshape(-1), reduction="none").view_as(targets)
    loss = (ce * answer).sum() / answer.sum().clamp(min=1)
    return loss + prompt_weight * (ce * prompt).sum() / prompt.sum().clamp(min=1)


def load_rows(path: str) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        rows = [json.loads(line) for line in f if line.strip()]
    if not rows:
        raise ValueError(f"{path}: no SFT examples")
    return rows


def _collate(pad_id: int):
    import torch

    def collate(batch):
        width = max(len(b["input_ids"]) for b in batch)
        ids = torch.full((len(batch), width), pad_id, dtype=torch.long)
        labels = torch.full((len(batch), width), IGNORE, dtype=torch.long)
        mask = torch.zeros((len(batch), width), dtype=torch.long)
        for i, b in enumerate(batch):
            n = len(b["input_ids"])
            ids[i, :n] = torch.tensor(b["input_ids"])
            labels[i, :n] = torch.tensor(b["labels"])
            mask[i, :n] = 1
        return {"input_ids": ids, "labels": labels, "attention_mask": mask}

    return collate


def train(cfg: SFTConfig) -> str:
    """Fine-tune and save; returns the folder of the adapter (or of the full model)."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer, Trainer, TrainingArguments, set_seed

    set_seed(cfg.seed)
    tokenizer = AutoTokenizer.from_pretrained(cfg.model)
    model = AutoModelForCausalLM.from_pretrained(cfg.model, dtype=torch.float32)
    if cfg.lora:
        from peft import LoraConfig, get_peft_model

        model = get_peft_model(model, LoraConfig(
            r=cfg.rank, lora_alpha=cfg.alpha, lora_dropout=cfg.dropout, target_modules=list(cfg.target_modules),
            modules_to_save=list(cfg.modules_to_save) or None, task_type="CAUSAL_LM"))
    data = [tokenize_example(tokenizer, r["messages"], cfg.max_length) for r in load_rows(cfg.data)]
    args = TrainingArguments(
        output_dir=os.path.join(cfg.output, "checkpoints"), per_device_train_batch_size=cfg.batch_size,
        num_train_epochs=cfg.epochs, max_steps=cfg.max_steps, learning_rate=cfg.learning_rate, seed=cfg.seed,
        data_seed=cfg.seed, use_cpu=True, save_strategy="no", report_to=[], logging_steps=10,
        warmup_steps=0, remove_unused_columns=False, disable_tqdm=False,
    )
    trainer_class = Trainer
    if cfg.prompt_loss_weight > 0:
        class WeightedTrainer(Trainer):
            def compute_loss(self, model, inputs, return_outputs=False, num_items_in_batch=None):
                labels = inputs.pop("labels")
                out = model(**inputs)
                loss = _weighted_loss(out.logits, inputs["input_ids"], labels, inputs["attention_mask"],
                                      cfg.prompt_loss_weight)
                return (loss, out) if return_outputs else loss

        trainer_class = WeightedTrainer
    trainer_class(model=model, args=args, train_dataset=data, data_collator=_collate(tokenizer.pad_token_id)).train()
    adapter_dir = os.path.join(cfg.output, "adapter" if cfg.lora else "model")
    model.save_pretrained(adapter_dir)
    tokenizer.save_pretrained(adapter_dir)
    if cfg.lora and cfg.merge:
        merged = model.merge_and_unload()
        merged.save_pretrained(os.path.join(cfg.output, "merged"))
        tokenizer.save_pretrained(os.path.join(cfg.output, "merged"))
    return adapter_dir
