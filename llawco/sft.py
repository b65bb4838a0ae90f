"""Supervised fine-tuning on law-citing data: LoRA through peft (or full fine-tuning), loss on the
assistant's turn only, its end token included.

The adapter is saved with `save_pretrained` so that vLLM can serve it (`--lora-modules name=path`, with
`--max-lora-rank` at least the adapter's rank; tested against a real vLLM in tests/test_vllm.py), and as a
merged model on request. It holds LoRA weights only: modules trained in full go into a copy of the base.

Runs on a GPU when there is one (bf16 where supported), with gradient accumulation, gradient checkpointing,
checkpoints and resume, and logging through `report_to`; `preset: large` holds LoRA settings for 8-14B
models. This uses transformers' `Trainer` rather than TRL's `SFTTrainer`: TRL 1.20 imports with the
transformers 5.27 installed here, but it brings datasets, pandas and pyarrow (289 MB), its trainer failed
here while preparing a 16-row dataset (datasets 5.2 hashing it with dill 0.4.1: "Can't pickle
MonthDayNano"), and what it would add is what this file already does in 40 lines: the loss mask from the
chat template's generation markers (TRL's `assistant_only_loss`) and a weighted prompt loss (no TRL option).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
from typing import Literal

import pydantic

from agents.planners import action_line_start
from jaxworld.config import Section
from jaxworld.files import write_text_atomic
from llawco.stages import stage_key, without_defaults

IGNORE = -100
ROWS_FILE = "training_rows.json"  # beside the trained model: how many rows max_length cut


# LoRA settings fit for 8-14B models (Qwen3-8B/14B, Llama-3-8B) on one 80 GB GPU: every linear layer,
# rank 16, bf16 weights, gradient checkpointing, an effective batch of 16 through accumulation. The defaults
# of the fields are the tiny CPU models' ("tiny"). A preset fills the keys a config leaves out.
PRESETS: dict[str, dict] = {
    "tiny": {},
    "large": {"rank": 16, "alpha": 32, "dropout": 0.05,
              "target_modules": ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"),
              "batch_size": 2, "gradient_accumulation_steps": 8, "gradient_checkpointing": True,
              "learning_rate": 1e-4, "warmup_steps": 20, "max_length": 4096, "save_steps": 200},
}
# Settings that change how a run is watched or saved, not what it learns (left out of cache keys).
NOT_LEARNED = ("report_to", "logging_steps", "save_steps", "save_total_limit", "resume")
# Settings added after committed results, with their defaults: at the default they stay out of cache keys
# and config hashes, so that what was trained before them keeps its key.
ADDED_AT_DEFAULT = {"thought_loss": True}


def without_added_defaults(settings: dict) -> dict:
    """The settings less those of `ADDED_AT_DEFAULT` that are at their defaults."""
    return without_defaults(settings, ADDED_AT_DEFAULT)


def learned_settings(settings: dict) -> dict:
    """The settings that change what is learned (logging and checkpointing do not: the same adapter)."""
    return {k: v for k, v in without_added_defaults(settings).items() if k not in NOT_LEARNED}


class SFTSettings(Section):
    """How to fine-tune (the `sft` section of a pipeline config); the model may come from a backbone."""

    model: str | None = None
    preset: Literal["tiny", "large"] | None = None  # PRESETS: defaults for the keys not given
    lora: bool = True
    rank: int = pydantic.Field(8, ge=1)
    alpha: int = pydantic.Field(16, ge=1)
    dropout: float = pydantic.Field(0.0, ge=0.0, lt=1.0)
    target_modules: tuple[str, ...] = ("q_proj", "k_proj", "v_proj", "o_proj")
    # Modules trained in full beside the LoRA (e.g. ("norm",): a LoRA on a barely trained base cannot move
    # tied, frozen embeddings far). vLLM refuses adapters that carry such modules, so the served adapter
    # holds the LoRA weights only and these modules are written into a copy of the base (`base/`) that the
    # adapter is served on: `--model OUT/base --lora-modules NAME=OUT/adapter`.
    modules_to_save: tuple[str, ...] = ()
    epochs: float = pydantic.Field(1.0, gt=0)
    batch_size: int = pydantic.Field(8, ge=1)
    gradient_accumulation_steps: int = pydantic.Field(1, ge=1)
    gradient_checkpointing: bool = False  # recompute activations in the backward pass: less memory, ~30% slower
    learning_rate: float = pydantic.Field(2e-4, gt=0)
    warmup_steps: int = pydantic.Field(0, ge=0)
    max_length: int = pydantic.Field(2048, ge=8)
    seed: int = 0
    merge: bool = False
    max_steps: int = pydantic.Field(-1, ge=-1)  # -1: as many as the epochs give
    # > 0: also learn the prompt text, with this weight on its mean token loss next to the answer's. A model
    # trained from scratch learns to read its observations much sooner this way (behaviour cloning).
    prompt_loss_weight: float = pydantic.Field(0.0, ge=0.0)
    # False: an answer's thought (`Thought: ...`, all before the line break ahead of its `Action:` line) is
    # out of the answer's loss (with prompt_loss_weight it weighs as prompt text): the model is taught to end
    # the thought it is shown and act after it, not to write it. Answers without an Action line are learned whole.
    thought_loss: bool = True
    device: Literal["auto", "cpu", "cuda"] = "auto"  # auto: CUDA when torch sees a GPU
    precision: Literal["auto", "fp32", "bf16", "fp16"] = "auto"  # auto: bf16 on a GPU that has it, else fp32
    save_steps: int = pydantic.Field(0, ge=0)  # a checkpoint every N optimizer steps (0: none)
    save_total_limit: int = pydantic.Field(2, ge=1)
    resume: bool = True  # continue from the last checkpoint of an interrupted run with the same data and settings
    report_to: tuple[Literal["tensorboard", "wandb"], ...] = ()  # logs under OUT/checkpoints/runs for tensorboard
    logging_steps: int = pydantic.Field(10, ge=1)

    @pydantic.model_validator(mode="before")
    @classmethod
    def _preset(cls, v):
        if isinstance(v, dict) and v.get("preset") in PRESETS:
            return {**PRESETS[v["preset"]], **v}
        return v


class SFTConfig(SFTSettings):
    """One fine-tuning run: the settings, the model to start from, the data and the output folder."""

    model: str
    data: str
    output: str


def tokenize_example(tokenizer, messages: list[dict], max_length: int, thought_loss: bool = True) -> dict:
    """input_ids and labels with everything but the assistant's answer (and its end token) masked, cut to
    their last `max_length` tokens; `length`, the row's length before the cut. `thought_loss=False` masks
    the answer's thought too (the tokens wholly before the line break ahead of its `Action:` line)."""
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
    if not thought_loss:
        mask = _without_thought(tokenizer, ids, mask, messages[-1]["content"])
    labels = [t if m else IGNORE for t, m in zip(ids, mask)]
    return {"input_ids": ids[-max_length:], "labels": labels[-max_length:], "length": len(ids)}


def _without_thought(tokenizer, ids: list[int], mask: list[int], answer: str) -> list[int]:
    """`mask` with the answer's thought tokens cleared: the longest run of answer tokens whose text lies
    wholly within the text before the answer's Action line, less its trailing blanks (the line break that
    ends the thought stays in the loss, as does a token across the boundary)."""
    start = action_line_start(answer)
    cut = len(answer[:start].rstrip()) if start else 0
    if not cut:
        return mask
    where = [i for i, m in enumerate(mask) if m]
    tokens = [ids[i] for i in where]

    def text(n: int) -> str:
        return tokenizer.decode(tokens[:n], skip_special_tokens=False, clean_up_tokenization_spaces=False)

    if not text(len(tokens)).startswith(answer[:cut]):
        raise ValueError("sft.thought_loss: false, but the chat template's answer tokens do not read as the "
                         "answer's text, so its thought cannot be told apart (use thought_loss: true)")
    lo, hi = 0, len(tokens)  # the largest n whose text ends at or before the Action line
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if len(text(mid)) <= cut else (lo, mid - 1)
    out = list(mask)
    for i in where[:lo]:
        out[i] = 0
    return out


def cut_rows(lengths: list[int], max_length: int) -> dict:
    """How many training rows were longer than `max_length` tokens, so that their prompts lost their first
    tokens (a row keeps its end, the answer; an evaluation sees the whole prompt): `rows`, `cut`, `longest`."""
    return {"rows": len(lengths), "cut": sum(n > max_length for n in lengths), "longest": max(lengths, default=0),
            "max_length": max_length}


def _weighted_loss(logits, input_ids, labels, attention_mask, prompt_weight: float):
    """Mean next-token loss on the answer plus `prompt_weight` times the mean loss on the prompt."""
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


def resolve_device(device: str) -> str:
    """`auto`: CUDA when torch sees a GPU, else the CPU."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("sft.device: cuda, but torch sees no CUDA device (allowed: auto, cpu, cuda)")
    return device


def resolve_precision(precision: str, device: str) -> str:
    """`auto`: bf16 on a GPU that supports it, fp16 on an older GPU, fp32 on the CPU."""
    import torch

    if precision == "auto":
        if device != "cuda":
            return "fp32"
        return "bf16" if torch.cuda.is_bf16_supported() else "fp16"
    if precision == "fp16" and device == "cpu":
        raise ValueError("sft.precision: fp16 needs a GPU (allowed on the CPU: auto, fp32, bf16)")
    return precision


def _check_reporters(report_to) -> None:
    import importlib.util

    for name in report_to:
        if importlib.util.find_spec(name) is None:
            raise ValueError(f"sft.report_to: {name} needs the {name} package (pip install -e '.[train]' "
                             f"for tensorboard, '.[wandb]' for wandb)")


def _fingerprint(cfg: SFTConfig) -> str:
    """What a checkpoint belongs to: the data and every setting that changes what is learned."""
    learned = learned_settings(cfg.model_dump())
    learned.pop("output")
    return stage_key([cfg.data], learned)


def _checkpoints(cfg: SFTConfig) -> tuple[str, bool]:
    """The checkpoint folder, and whether to resume from it: only checkpoints of the same data and
    settings count (others are removed, so a changed run cannot continue a stale one)."""
    folder = os.path.join(cfg.output, "checkpoints")
    stamp, key = os.path.join(folder, "fingerprint.txt"), _fingerprint(cfg)
    if os.path.isdir(folder):
        old = None
        if os.path.exists(stamp):
            with open(stamp, encoding="utf-8") as f:
                old = f.read().strip()
        if old != key:
            shutil.rmtree(folder)
    write_text_atomic(stamp, key)
    has = any(n.startswith("checkpoint-") for n in os.listdir(folder))
    return folder, cfg.resume and has


def train(cfg: SFTConfig) -> str:
    """Fine-tune and save; returns the folder of the adapter (or of the full model).

    On a GPU (device auto) in bf16 where it has it; gradient accumulation and checkpointing as configured;
    checkpoints every `save_steps` with resume after an interruption; logs through `report_to`. The
    adapter holds LoRA weights only (vLLM serves it); with `modules_to_save` those modules go into
    OUT/base, the base the adapter is served on."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer, Trainer, TrainingArguments, set_seed

    from agents.llm.hf import check_model_path

    check_model_path(cfg.model)
    device = resolve_device(cfg.device)
    precision = resolve_precision(cfg.precision, device)
    _check_reporters(cfg.report_to)
    set_seed(cfg.seed)
    tokenizer = AutoTokenizer.from_pretrained(cfg.model)
    # LoRA keeps the frozen base in the half precision it trains in (a 14B base: 28 GB instead of 56);
    # full fine-tuning keeps fp32 master weights and autocasts.
    half = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(precision)
    model = AutoModelForCausalLM.from_pretrained(cfg.model, dtype=half if (cfg.lora and half) else torch.float32)
    if cfg.gradient_checkpointing:
        model.config.use_cache = False
    if cfg.lora:
        from peft import LoraConfig, get_peft_model

        if cfg.gradient_checkpointing:
            model.enable_input_require_grads()  # frozen embeddings: checkpointed blocks still need a grad path
        model = get_peft_model(model, LoraConfig(
            r=cfg.rank, lora_alpha=cfg.alpha, lora_dropout=cfg.dropout, target_modules=list(cfg.target_modules),
            modules_to_save=list(cfg.modules_to_save) or None, task_type="CAUSAL_LM"))
    data = [tokenize_example(tokenizer, r["messages"], cfg.max_length, cfg.thought_loss) for r in load_rows(cfg.data)]
    cut = cut_rows([row.pop("length") for row in data], cfg.max_length)
    if cut["cut"]:
        print(f"sft: {cut['cut']} of {cut['rows']} rows are longer than max_length {cfg.max_length} tokens "
              f"(the longest {cut['longest']}): their prompts lose their first tokens", file=sys.stderr)
    folder, resume = _checkpoints(cfg)
    # transformers 5.2x renamed gradient_checkpointing to activation_checkpointing (the old name warns).
    fields = {f.name for f in dataclasses.fields(TrainingArguments)}
    ac = "activation_checkpointing" if "activation_checkpointing" in fields else "gradient_checkpointing"
    checkpointing = {ac: cfg.gradient_checkpointing}
    if cfg.gradient_checkpointing:
        checkpointing[ac + "_kwargs"] = {"use_reentrant": False}
    args = TrainingArguments(
        output_dir=folder, per_device_train_batch_size=cfg.batch_size,
        gradient_accumulation_steps=cfg.gradient_accumulation_steps, **checkpointing,
        num_train_epochs=cfg.epochs, max_steps=cfg.max_steps, learning_rate=cfg.learning_rate, seed=cfg.seed,
        data_seed=cfg.seed, use_cpu=device == "cpu", bf16=precision == "bf16", fp16=precision == "fp16",
        save_strategy="steps" if cfg.save_steps else "no", save_steps=cfg.save_steps or 500,
        save_total_limit=cfg.save_total_limit, report_to=list(cfg.report_to) or "none",
        logging_steps=cfg.logging_steps, warmup_steps=cfg.warmup_steps, remove_unused_columns=False,
        disable_tqdm=False,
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
    trainer = trainer_class(model=model, args=args, train_dataset=data, data_collator=_collate(tokenizer.pad_token_id))
    trainer.train(resume_from_checkpoint=True if resume else None)
    out_dir = os.path.join(cfg.output, "adapter" if cfg.lora else "model")
    model.save_pretrained(out_dir)
    tokenizer.save_pretrained(out_dir)
    write_text_atomic(os.path.join(cfg.output, ROWS_FILE), json.dumps(cut))
    if cfg.lora and cfg.modules_to_save:
        split_modules_to_save(out_dir, cfg.model, os.path.join(cfg.output, "base"), tokenizer)
    if cfg.lora and cfg.merge:
        merged = model.merge_and_unload()
        merged.save_pretrained(os.path.join(cfg.output, "merged"))
        tokenizer.save_pretrained(os.path.join(cfg.output, "merged"))
    return out_dir


def split_modules_to_save(adapter_dir: str, base_model: str, base_dir: str, tokenizer=None) -> None:
    """Make an adapter with `modules_to_save` servable by vLLM (which refuses such modules): their trained
    weights go into a copy of the base model at `base_dir`, and the adapter keeps its LoRA weights only,
    with `modules_to_save: null` and `base_dir` as its base. The copy with the adapter computes exactly
    what the peft model with its saved modules does."""
    from safetensors.torch import load_file, save_file
    from transformers import AutoModelForCausalLM

    from jaxworld.files import write_json_atomic

    weights_path = os.path.join(adapter_dir, "adapter_model.safetensors")
    weights = load_file(weights_path)
    lora = {k: v for k, v in weights.items() if "lora_" in k}
    full = {k.removeprefix("base_model.model."): v for k, v in weights.items() if "lora_" not in k}
    base = AutoModelForCausalLM.from_pretrained(base_model, dtype="auto")
    own = base.state_dict()
    unknown = sorted(k for k in full if k not in own)
    if unknown:
        raise ValueError(f"{adapter_dir}: saved modules {unknown[:3]} are not weights of {base_model!r}")
    for k, v in full.items():
        full[k] = v.to(own[k].dtype)
    base.load_state_dict(full, strict=False)
    base.save_pretrained(base_dir)
    if tokenizer is not None:
        tokenizer.save_pretrained(base_dir)
    tmp = weights_path + ".tmp"
    save_file(lora, tmp, metadata={"format": "pt"})
    os.replace(tmp, weights_path)
    config_path = os.path.join(adapter_dir, "adapter_config.json")
    with open(config_path, encoding="utf-8") as f:
        config = json.load(f)
    config.update(modules_to_save=None, base_model_name_or_path=os.path.abspath(base_dir))
    write_json_atomic(config_path, config, indent=2)


def served_base(tuned: str) -> str | None:
    """The base model a tuned adapter folder must be served on when it is not the model it was trained
    from (`base/`, written when modules were trained in full), else None."""
    base = os.path.join(tuned, "base")
    return base if os.path.isdir(base) else None
