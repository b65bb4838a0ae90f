"""Fine-tuning settings (device, precision, presets, accumulation, checkpointing, resume, logging), servable
adapters (LoRA weights only), and bad model / adapter paths."""

import importlib.util
import json
import shutil

import pytest
import torch

from llawco.sft import SFTConfig, SFTSettings, resolve_device, resolve_precision, served_base, train

ROW = {"messages": [{"role": "user", "content": "go"}, {"role": "assistant", "content": "Thought: Law X\nAction: A"}]}


@pytest.fixture
def data(tmp_path):
    path = tmp_path / "sft.jsonl"
    path.write_text("\n".join(json.dumps(ROW) for _ in range(16)) + "\n")
    return str(path)


def _logits(model, ids=torch.tensor([[5, 6, 7, 8, 9]])):
    with torch.no_grad():
        return model.eval()(ids).logits


def test_default_adapter_holds_lora_weights_only(tmp_path, tiny_model, data):
    from safetensors.torch import load_file

    adapter = train(SFTConfig(model=tiny_model, data=data, output=str(tmp_path / "out"), max_steps=1, batch_size=4))
    config = json.loads(open(f"{adapter}/adapter_config.json").read())
    assert config["modules_to_save"] is None  # vLLM refuses anything else
    assert all("lora_" in k for k in load_file(f"{adapter}/adapter_model.safetensors"))
    assert served_base(str(tmp_path / "out")) is None


def test_modules_trained_in_full_go_into_the_adapters_own_base(tmp_path, tiny_model, data):
    from peft import PeftModel
    from safetensors.torch import load_file
    from transformers import AutoModelForCausalLM

    out = tmp_path / "out"
    adapter = train(SFTConfig(model=tiny_model, data=data, output=str(out), max_steps=3, batch_size=4,
                              learning_rate=1e-2, modules_to_save=("norm",), merge=True))
    base = served_base(str(out))
    config = json.loads(open(f"{adapter}/adapter_config.json").read())
    assert base == str(out / "base") and config["modules_to_save"] is None
    assert config["base_model_name_or_path"] == base
    assert all("lora_" in k for k in load_file(f"{adapter}/adapter_model.safetensors"))
    # The base copy with the LoRA-only adapter is the trained model: the merged model gives the same logits.
    served = PeftModel.from_pretrained(AutoModelForCausalLM.from_pretrained(base), adapter)
    merged = AutoModelForCausalLM.from_pretrained(str(out / "merged"))
    assert torch.allclose(_logits(served), _logits(merged), atol=1e-4)
    on_original = PeftModel.from_pretrained(AutoModelForCausalLM.from_pretrained(tiny_model), adapter)
    assert not torch.allclose(_logits(on_original), _logits(merged), atol=1e-4)  # the norm was trained


def test_checkpoints_resume_and_accumulate_with_gradient_checkpointing(tmp_path, tiny_model, data):
    from safetensors.torch import load_file, save_file

    def run(out, **kw):
        settings = {"max_steps": 4, "batch_size": 2, "gradient_accumulation_steps": 2,
                    "gradient_checkpointing": True, "learning_rate": 1e-2, "save_steps": 2, **kw}
        cfg = SFTConfig(model=tiny_model, data=data, output=str(out), **settings)
        return load_file(f"{train(cfg)}/adapter_model.safetensors")

    def same(a, b):
        return a.keys() == b.keys() and all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)

    whole = run(tmp_path / "whole")
    ckpts = sorted(p.name for p in (tmp_path / "whole" / "checkpoints").glob("checkpoint-*"))
    assert ckpts == ["checkpoint-2", "checkpoint-4"]
    state = json.loads((tmp_path / "whole" / "checkpoints" / "checkpoint-4" / "trainer_state.json").read_text())
    assert state["global_step"] == 4

    def interrupted(name, nudge=0.0):
        """A run stopped after step 2: only its step-2 checkpoint on disk (its weights nudged, to see them used)."""
        cut = tmp_path / name
        shutil.copytree(tmp_path / "whole" / "checkpoints", cut / "checkpoints")
        shutil.rmtree(cut / "checkpoints" / "checkpoint-4")
        if nudge:
            path = cut / "checkpoints" / "checkpoint-2" / "adapter_model.safetensors"
            w = load_file(str(path))
            save_file({k: v + nudge for k, v in w.items()}, str(path))
        return cut

    assert same(run(interrupted("cut")), whole)  # resumed at step 2: the uninterrupted run's weights
    assert not same(run(interrupted("nudged", 0.1)), whole)  # ... and it did start from the checkpoint
    # Checkpoints of other settings are not resumed: they are removed and the run starts afresh.
    fresh = run(tmp_path / "fresh", learning_rate=5e-3)
    assert same(run(interrupted("other", 0.1), learning_rate=5e-3), fresh)


def test_device_precision_and_presets():
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_precision("auto", "cpu") == "fp32" and resolve_precision("bf16", "cpu") == "bf16"
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sft.device: cuda, but torch sees no CUDA device"):
            resolve_device("cuda")
    with pytest.raises(ValueError, match="sft.precision: fp16 needs a GPU"):
        resolve_precision("fp16", "cpu")
    large = SFTSettings(preset="large")
    assert (large.rank, large.alpha, large.gradient_accumulation_steps, large.gradient_checkpointing) == (16, 32, 8, True)
    assert "down_proj" in large.target_modules and large.precision == "auto"
    assert SFTSettings(preset="large", rank=4).rank == 4  # what a config says wins over the preset
    assert SFTSettings().rank == 8 and SFTSettings().modules_to_save == ()  # the tiny defaults
    assert SFTSettings(**SFTSettings(preset="large", rank=4).model_dump()).rank == 4  # dumps round-trip
    with pytest.raises(ValueError, match="preset"):
        SFTSettings(preset="huge")
    with pytest.raises(ValueError, match="report_to"):
        SFTSettings(report_to=["mlflow"])


def test_report_to_tensorboard(tmp_path, tiny_model, data):
    cfg = SFTConfig(model=tiny_model, data=data, output=str(tmp_path / "out"), max_steps=2, batch_size=4,
                    report_to=("tensorboard",), logging_steps=1)
    if importlib.util.find_spec("tensorboard") is None:
        with pytest.raises(ValueError, match=r"sft.report_to: tensorboard needs the tensorboard package"):
            train(cfg)
    else:
        train(cfg)
        assert list((tmp_path / "out" / "checkpoints" / "runs").rglob("events.out.tfevents.*"))


def test_missing_model_and_foreign_adapter_are_named(tmp_path, tiny_model, data):
    from agents.llm.hf import HFBackend

    with pytest.raises(ValueError, match=r"model path '/no/such/model' does not exist"):
        HFBackend("/no/such/model")
    with pytest.raises(ValueError, match=r"model 'runs/no-such-model': no such folder here"):
        HFBackend("runs/no-such-model")  # looks like a hub id, but the hub is off in tests
    with pytest.raises(ValueError, match=r"model path '/no/such/model' does not exist"):
        train(SFTConfig(model="/no/such/model", data=data, output=str(tmp_path / "x")))
    with pytest.raises(ValueError, match=r"adapter path '/no/such/adapter' does not exist"):
        HFBackend(tiny_model, adapter="/no/such/adapter")
    adapter = train(SFTConfig(model=tiny_model, data=data, output=str(tmp_path / "out"), max_steps=1, batch_size=4))
    assert HFBackend(tiny_model, adapter=adapter).name.endswith("+adapter")
    copy = tmp_path / "copy"  # a copy of the same model is the same model
    shutil.copytree(tiny_model, copy)
    HFBackend(str(copy), adapter=adapter)
    other = tmp_path / "other"  # another model: a different config
    shutil.copytree(tiny_model, other)
    config = json.loads((other / "config.json").read_text())
    config["rms_norm_eps"] = 1e-3
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=rf"adapter '{adapter}' was trained for base model '{tiny_model}', not for '{other}'"):
        HFBackend(str(other), adapter=adapter)


def test_rows_longer_than_max_length_are_counted_beside_the_model(tmp_path, tiny_model, capsys):
    from transformers import AutoTokenizer

    from llawco.sft import ROWS_FILE, tokenize_example

    long_row = {"messages": [{"role": "user", "content": "go to the kitchen and look " * 20},
                             {"role": "assistant", "content": "Action: A"}]}
    path = tmp_path / "sft.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in [ROW] * 6 + [long_row] * 2) + "\n")
    tok = AutoTokenizer.from_pretrained(tiny_model)
    short, long = (len(tokenize_example(tok, r["messages"], 10**6)["input_ids"]) for r in (ROW, long_row))
    assert short < 48 < long
    train(SFTConfig(model=tiny_model, data=str(path), output=str(tmp_path / "out"), max_steps=1, batch_size=4,
                    max_length=48, lora=False))
    assert json.loads((tmp_path / "out" / ROWS_FILE).read_text()) == {"rows": 8, "cut": 2, "longest": long,
                                                                        "max_length": 48}
    assert "2 of 8 rows are longer than max_length 48 tokens" in capsys.readouterr().err
    # What is cut is the prompt's start: the answer is kept whole.
    full, cut = (tokenize_example(tok, long_row["messages"], n) for n in (10**6, 48))
    assert cut["input_ids"] == full["input_ids"][-48:] and cut["labels"] == full["labels"][-48:]


def test_a_thought_out_of_the_loss_is_not_learned_and_the_action_is(tmp_path, tiny_model, tiny_tokenizer):
    """Trained on the same rows, the model with `thought_loss: false` learns the action after the thought,
    and the thought itself hardly at all."""
    from transformers import AutoModelForCausalLM

    from llawco.sft import IGNORE, tokenize_example

    row = {"messages": [{"role": "user", "content": "go"},
                        {"role": "assistant", "content": "Thought: Carry Full Loads | both hands full\nAction: B"}]}
    path = tmp_path / "sft.jsonl"
    path.write_text("\n".join(json.dumps(row) for _ in range(32)) + "\n")
    tok = tiny_tokenizer
    ex = tokenize_example(tok, row["messages"], 512)
    acting = tokenize_example(tok, row["messages"], 512, thought_loss=False)
    ids = torch.tensor([ex["input_ids"]])
    answer = [i for i, l in enumerate(ex["labels"]) if l != IGNORE]
    action = [i for i, l in enumerate(acting["labels"]) if l != IGNORE]
    thought = [i for i in answer if i not in action]
    assert thought and action

    def losses(model_dir):
        with torch.no_grad():
            logp = AutoModelForCausalLM.from_pretrained(model_dir)(ids).logits[0].log_softmax(-1)
        nll = [-logp[i - 1, ids[0, i]].item() for i in range(1, ids.shape[1])]
        return (sum(nll[i - 1] for i in thought) / len(thought), sum(nll[i - 1] for i in action) / len(action))

    trained = {}
    for flag in (True, False):
        out = train(SFTConfig(model=tiny_model, data=str(path), output=str(tmp_path / str(flag)), lora=False,
                              max_steps=16, batch_size=4, learning_rate=1e-2, thought_loss=flag))
        trained[flag] = losses(out)
    before = losses(tiny_model)
    # (mean token loss of the thought, of the action): before about (6.9, 6.9); after (2.0, 2.1) with the
    # whole answer learned, (6.0, 1.1) with the thought out of the loss.
    assert trained[True][0] < 0.5 * trained[False][0] and trained[False][0] > 0.75 * before[0]
    assert trained[False][1] < 0.4 * before[1] and trained[True][1] < 0.4 * before[1]  # the action is learned
