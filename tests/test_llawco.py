"""The law pipeline: law files, tolerant law parsing, stages with scripted analysts, SFT, the whole chain."""

import collections
import json
import os
import warnings

import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.llm.scripted import ScriptedBackend
from llawco import stages
from llawco.analysts import LLMAnalyst, RulesAnalyst, detect_patterns
from llawco.laws import Law, LawWarning, cited_law, load_laws, parse_laws, save_laws

LAWS = [Law("Prioritize Containers", "Fetch a container first."), Law("Divide the Rooms", "Split the rooms.")]


def test_law_file_round_trip_and_errors(tmp_path):
    path = tmp_path / "laws.yaml"
    save_laws(str(path), [Law("A Law", "Do it.", ("ep1",))])
    assert load_laws(str(path)) == [Law("A Law", "Do it.", ("ep1",))]
    for text, msg in [("", "non-empty list"), ("laws: []", "non-empty list"), ("laws: [{name: x}]", "'description'"),
                      ("laws: [ {", "not valid YAML"),
                      ("laws: [{name: a, description: b}, {name: A, description: c}]", "duplicate law name")]:
        path.write_text(text)
        with pytest.raises(ValueError, match=msg):
            load_laws(str(path))
    with pytest.raises(ValueError, match="does not exist"):
        load_laws(str(tmp_path / "missing.yaml"))


@pytest.mark.parametrize("answer,names,repairs", [
    ('{"Plan First": "Make a plan.", "Talk": "Say what you do."}', ["Plan First", "Talk"], 0),
    ('```json\n{"Plan First": "Make a plan."}\n```', ["Plan First"], 1),
    ('Sure! Here are the laws: {"Plan First": "Make a plan."} Hope it helps.', ["Plan First"], 1),
    ('{"A": "1", "B": "2", "C": "3", "D": "4"}', ["A", "B", "C"], 1),
    ('[{"name": "A", "description": "1"}, {"name": "A", "description": "2"}]', ["A"], 1),
])
def test_parse_laws_repairs_with_warnings(answer, names, repairs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LawWarning)
        laws = parse_laws(answer, 3)
    assert [l.name for l in laws] == names
    assert len([w for w in caught if issubclass(w.category, LawWarning)]) == repairs


def test_parse_laws_refuses_nothing_usable():
    for bad in ("no json here", "{}", '{"A": ""}', ""):
        with pytest.raises(ValueError, match="no usable laws"):
            parse_laws(bad, 5)


def test_a_thought_must_cite_exactly_one_law():
    assert cited_law("By Divide the Rooms I go left.", LAWS).name == "Divide the Rooms"
    assert cited_law("No law here.", LAWS) is None
    assert cited_law("Prioritize Containers and Divide the Rooms.", LAWS) is None
    assert cited_law("divide the rooms (wrong case)", LAWS) is None


@pytest.fixture(scope="module")
def traces(tmp_path_factory):
    """Heuristic traces with prompts, short episodes (600 frames), from the real harness."""
    from agents.harness import Harness

    out = str(tmp_path_factory.mktemp("traces"))
    cfg = {"name": "collect", "split": "tdw24-train", "episodes": 6, "batch_size": 6, "style": "compact",
           "agents": [{"planner": "heuristic"}, {"planner": "heuristic"}], "trace_jax_prompts": True,
           "world": {"max_frames": 600, "move_frames": 6}, "output": out}
    Harness(cfg, {}).run(progress=False)
    return out


def test_rules_analyst_reads_ground_truth(traces):
    from llawco.traces import load_records

    recs = load_records(traces)
    patterns = [detect_patterns(r) for r in recs]
    assert any(patterns)
    analyst = RulesAnalyst()
    with pytest.raises(ValueError, match="fitted"):
        analyst.failure_reason(recs[0])
    analyst.fit(recs, tau=0.5)
    reasons = [analyst.failure_reason(r) for r in recs]
    assert all(r is None or r.startswith("The episode failed because the agents ") for r in reasons)


def test_stages_with_a_scripted_llm_analyst(tmp_path, traces):
    answers = {"Reason:": "Both robots explored the same room.",
               "Laws (JSON):": '```json\n{"Divide the Rooms": "Split the rooms.", "Talk": "Say your plan."}\n```',
               "Answer:": "yes, they split the work."}
    calls = {"reflect": 0}

    def fn(request):
        text = request.messages[-1][1]
        if text.rstrip().endswith("Thought:"):
            calls["reflect"] += 1
            # Every other thought cites no law: it is regenerated once, and when that fails too, dropped.
            return "I follow Divide the Rooms here." if calls["reflect"] % 3 else "I just do it."
        return next(v for k, v in answers.items() if text.rstrip().endswith(k))

    analyst = LLMAnalyst(ScriptedBackend(fn))
    n = stages.analyze(traces, str(tmp_path / "reasons.jsonl"), analyst, tau=0.5)
    assert n["rows"] > 0 and n["no_reason"] == 0  # the LLM analyst always answers
    rows = stages.read_jsonl(str(tmp_path / "reasons.jsonl"))
    assert rows[0]["reason"] == "Both robots explored the same room."
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LawWarning)
        laws = stages.summarize(str(tmp_path / "reasons.jsonl"), str(tmp_path / "laws.yaml"), analyst, k=5)
    assert [l.name for l in laws] == ["Divide the Rooms", "Talk"]
    assert set(load_laws(str(tmp_path / "laws.yaml"))[0].provenance) == {r["episode_id"] for r in rows}
    kept = stages.select(traces, str(tmp_path / "laws.yaml"), str(tmp_path / "kept.jsonl"), analyst, tau=0.5)
    assert kept >= 1
    counts = stages.reflect(traces, str(tmp_path / "laws.yaml"), str(tmp_path / "kept.jsonl"),
                            str(tmp_path / "sft.jsonl"), analyst)
    assert counts["examples"] > 0 and counts["regenerated"] > 0
    sft = stages.read_jsonl(str(tmp_path / "sft.jsonl"))
    assert all(r["law"] == "Divide the Rooms" for r in sft)
    msg = sft[0]["messages"]
    assert [m["role"] for m in msg] == ["system", "user", "assistant"]
    assert "Divide the Rooms: Split the rooms." in msg[1]["content"]
    assert msg[2]["content"].startswith("Thought: ") and "\nAction: " in msg[2]["content"]


def test_summarize_without_json_is_a_clear_error(tmp_path):
    (tmp_path / "reasons.jsonl").write_text(json.dumps({"episode_id": "e", "rho": 0.1, "reason": "slow"}) + "\n")
    analyst = LLMAnalyst(ScriptedBackend(lambda r: "I cannot help with that."))
    with pytest.raises(ValueError, match="no usable laws"):
        stages.summarize(str(tmp_path / "reasons.jsonl"), str(tmp_path / "laws.yaml"), analyst, k=5)


def test_loss_mask_covers_the_answer_and_its_end_token(tiny_model):
    from transformers import AutoTokenizer

    from llawco.sft import IGNORE, tokenize_example

    tok = AutoTokenizer.from_pretrained(tiny_model)
    msgs = [{"role": "system", "content": "S"}, {"role": "user", "content": "obs"},
            {"role": "assistant", "content": "Thought: ok\nAction: B"}]
    ex = tokenize_example(tok, msgs, 512)
    trained = [t for t, l in zip(ex["input_ids"], ex["labels"]) if l != IGNORE]
    assert tok.decode(trained) == "Thought: ok\nAction: B<|im_end|>"
    end = tok.convert_tokens_to_ids("<|im_end|>")
    assert trained[-1] == end
    prompt_len = len(tok.apply_chat_template(msgs[:-1], add_generation_prompt=True, tokenize=True, return_dict=True)["input_ids"])
    assert all(l == IGNORE for l in ex["labels"][:prompt_len])


@given(thought=st.text(alphabet="abc |:.\n", min_size=1, max_size=40), action=st.sampled_from(["B", "go to the bed"]))
@settings(max_examples=40, deadline=None)
def test_a_thought_out_of_the_loss_leaves_its_line_break_and_the_action_in_it(tiny_tokenizer, thought, action):
    from llawco.sft import IGNORE, tokenize_example

    tok = tiny_tokenizer
    answer = f"Thought: {thought}\nAction: {action}"
    msgs = [{"role": "system", "content": "S"}, {"role": "user", "content": "obs"},
            {"role": "assistant", "content": answer}]
    whole, acting = tokenize_example(tok, msgs, 512), tokenize_example(tok, msgs, 512, thought_loss=False)
    assert acting["input_ids"] == whole["input_ids"]
    learned = [i for i, l in enumerate(whole["labels"]) if l != IGNORE]
    kept = [i for i, l in enumerate(acting["labels"]) if l != IGNORE]
    assert kept == learned[len(learned) - len(kept):]  # the thought's tokens leave from the answer's start
    text = tok.decode([whole["input_ids"][i] for i in kept])
    assert text.endswith(f"Action: {action}<|im_end|>")
    thought_text = tok.decode([whole["input_ids"][i] for i in learned[:len(learned) - len(kept)]])
    assert answer.startswith(thought_text) and len(thought_text) <= len(answer[:answer.rindex("Action:")].rstrip())
    if not thought.strip(" \n"):
        return
    assert "\nAction:" in text  # the line break that ends the thought is learned
    assert thought_text.startswith("Thought:")


def test_an_answer_without_an_action_line_is_learned_whole_without_the_thought_loss(tiny_tokenizer):
    from llawco.sft import tokenize_example

    tok = tiny_tokenizer
    msgs = [{"role": "user", "content": "obs"}, {"role": "assistant", "content": "go to the bed"}]
    assert tokenize_example(tok, msgs, 512, thought_loss=False) == tokenize_example(tok, msgs, 512)


def test_sft_adapter_save_reload_and_merge_give_the_same_logits(tmp_path, tiny_model):
    from peft import PeftModel
    from transformers import AutoModelForCausalLM

    from llawco.sft import SFTConfig, train

    data = tmp_path / "sft.jsonl"
    row = {"messages": [{"role": "user", "content": "go"}, {"role": "assistant", "content": "Thought: Law X\nAction: A"}]}
    data.write_text("\n".join(json.dumps(row) for _ in range(8)) + "\n")
    adapter = train(SFTConfig(model=tiny_model, data=str(data), output=str(tmp_path / "out"), max_steps=3,
                              batch_size=4, merge=True, learning_rate=1e-2))
    ids = torch.tensor([[5, 6, 7, 8]])
    base = AutoModelForCausalLM.from_pretrained(tiny_model)
    base_logits = base(ids).logits
    tuned = PeftModel.from_pretrained(base, adapter).eval()
    merged = AutoModelForCausalLM.from_pretrained(str(tmp_path / "out" / "merged")).eval()
    with torch.no_grad():
        a, b = tuned(ids).logits, merged(ids).logits
    assert torch.allclose(a, b, atol=1e-4)
    assert not torch.allclose(a, base_logits, atol=1e-4)  # training changed something


def test_whole_chain_on_a_tiny_config_and_resume(tmp_path, tiny_model):
    from llawco.pipeline import load_pipeline_config, run

    collect = {"name": "c", "split": "tdw24-train", "episodes": 6, "batch_size": 6, "style": "compact",
               "agents": [{"planner": "heuristic"}, {"planner": "heuristic"}], "trace_jax_prompts": True,
               "world": {"max_frames": 600, "move_frames": 6}}
    evaluate = {"name": "e", "split": "tdw24-test", "episodes": 2, "batch_size": 2, "style": "compact",
                "agents": [{"planner": "llawco", "backend": "m"}, {"planner": "heuristic"}],
                "backends": {"m": {"type": "hf", "model": tiny_model}}, "world": {"max_frames": 600, "move_frames": 6},
                "sampling": {"temperature": 0.0, "max_tokens": 8}}
    for name, data in (("collect.yaml", collect), ("eval.yaml", evaluate)):
        (tmp_path / name).write_text(yaml.safe_dump(data))
    pipe = {"name": "t", "run_dir": str(tmp_path / "run"), "collect": {"config": str(tmp_path / "collect.yaml")},
            "tau": 0.5, "k": 3, "analyst": {"kind": "rules", "max_breaks": 10},
            "sft": {"model": tiny_model, "max_steps": 2, "batch_size": 4, "max_length": 1024},
            "eval": {"config": str(tmp_path / "eval.yaml")}}
    (tmp_path / "pipe.yaml").write_text(yaml.safe_dump(pipe))
    cfg = load_pipeline_config(str(tmp_path / "pipe.yaml"))
    first = run(cfg)
    assert first["laws"] == first["select"] == first["sft"] == "ran"
    assert first["analyze"]["rows"] > 0  # the analyze stage reports its reasons and the episodes with none
    assert first["reflect"]["examples"] > 0 and "llawco+heuristic" in first["eval"]
    run_dir = tmp_path / "run"
    snapshot = {p: (run_dir / p).read_bytes() for p in ("reasons.jsonl", "laws.yaml", "retained.jsonl", "sft.jsonl")}
    again = run(cfg)
    assert again["analyze"] == again["laws"] == again["select"] == again["reflect"] == again["sft"] == "skipped"
    assert {p: (run_dir / p).read_bytes() for p in snapshot} == snapshot
    assert os.path.isdir(run_dir / "sft" / "adapter")


def test_pipeline_with_state_laws_writes_both_laws_of_a_state_and_cites_them_before_their_action(tmp_path, traces):
    """`analyst.state_laws: true` through the pipeline's own stages: laws.yaml holds a state law's pair with
    the same evidence, and reflection cites a state law only before its action."""
    from llawco import pipeline, stages
    from llawco.analysts import STATE_LAWS
    from llawco.laws import cited_law, load_laws

    cfg = pipeline.validate_pipeline_config(
        {"traces": traces, "tau": 1.0, "k": 10, "filter": False, "answers": "texts", "run_dir": str(tmp_path / "run"),
         "analyst": {"kind": "rules", "max_breaks": 10, "room_fact": "status", "state_laws": True, "full_load": 2}})
    pipeline.run(cfg, ("analyze", "laws", "select", "reflect"))
    laws = load_laws(str(tmp_path / "run" / "laws.yaml"))
    by_name = {l.name: l for l in laws}
    pairs = [[law[0] for law in STATE_LAWS[p]] for p in STATE_LAWS]
    assert any(pair[0] in by_name for pair in pairs), [l.name for l in laws]
    for pair in pairs:
        assert (pair[0] in by_name) == (pair[1] in by_name)
        if pair[0] in by_name:
            assert by_name[pair[0]].evidence == by_name[pair[1]].evidence
    action_of = {law[0]: law[3] for p in STATE_LAWS for law in STATE_LAWS[p]}
    prefix = {"go_to": "go to ", "explore": "explore ", "grasp_target": "go grasp target ", "transport": "transport "}
    seen = 0
    for row in stages.read_jsonl(str(tmp_path / "run" / "sft.jsonl")):
        thought, action = row["messages"][2]["content"][len("Thought: "):].split("\nAction: ")
        law = cited_law(thought, laws)
        if law is not None and law.name in action_of:
            assert action.startswith(prefix[action_of[law.name]]), (thought, action)
            seen += 1
    assert seen


def test_sft_replays_the_same_backbone_rows_for_every_variant(tmp_path, traces, tiny_model):
    """`sft.replay` mixes a drawn set of the backbone's imitation rows into the SFT data: the same rows
    whatever the variant's data, part of the adapter's key; `replay: 0` keeps the keys of before."""
    import shutil

    from llawco import backbone, pipeline, stages
    from llawco.sft import ROWS_FILE

    bb = tmp_path / "bb"
    shutil.copytree(tiny_model, bb / "model")
    imitation = backbone.imitation_rows(traces, "texts", max_examples=30)
    stages._write_jsonl(backbone.imitation_data(str(bb)), imitation)
    base = {"traces": traces, "tau": 0.5, "k": 3, "analyst": {"kind": "rules", "max_breaks": 10},
            "answers": "texts", "backbone": {"dir": str(bb)}, "sft_cache": str(tmp_path / "cache"),
            "sft": {"lora": False, "max_steps": 1, "batch_size": 2, "max_length": 1024, "replay": 12}}
    mixed = {}
    for name, filt in (("full", True), ("no_filter", False)):
        cfg = pipeline.validate_pipeline_config({**base, "run_dir": str(tmp_path / name), "filter": filt})
        report = pipeline.run(cfg, ("analyze", "laws", "select", "reflect", "sft"))
        assert report["sft"] == "ran"
        own = stages.read_jsonl(str(tmp_path / name / "sft.jsonl"))
        rows = stages.read_jsonl(str(tmp_path / name / "sft.replay.jsonl"))
        assert rows[:len(own)] == own and len(rows) == len(own) + 12
        mixed[name] = rows[len(own):]
        assert all(r in imitation for r in mixed[name])
        # The ablation's report reads how many of the rows max_length cut from where the model was trained.
        assert pipeline.played_model_dir(cfg) == pipeline.sft_dir(cfg)
        with open(os.path.join(pipeline.sft_dir(cfg), ROWS_FILE)) as f:
            assert json.load(f)["rows"] == len(rows)
    assert pipeline.played_model_dir({**cfg, "sft": None}) == str(bb)
    assert pipeline.played_model_dir({**cfg, "student": "population"}) is None
    assert mixed["full"] == mixed["no_filter"]  # drawn with the SFT seed, not from the variant's data
    cfg = pipeline.validate_pipeline_config({**base, "run_dir": str(tmp_path / "full")})
    assert pipeline.run(cfg, ("sft",))["sft"] == "skipped"
    plain = pipeline.validate_pipeline_config({**base, "run_dir": str(tmp_path / "full"),
                                               "sft": {**base["sft"], "replay": 0}})
    assert pipeline.sft_dir(plain) != pipeline.sft_dir(cfg)
    assert "replay" not in pipeline._sft_settings(plain)  # adapters trained before the option keep their keys
    with pytest.raises(ValueError, match="sft.replay: 12 replays a backbone's imitation rows"):
        pipeline.validate_pipeline_config({**base, "backbone": None})
    with pytest.raises(ValueError, match="sft.replay: Input should be greater than or equal to 0"):
        pipeline.validate_pipeline_config({**base, "sft": {"replay": -1}})


def test_law_frequency_and_intervention_study(tmp_path):
    from jaxworld import types as T
    from jaxworld.text.menu import Command, Option
    from llawco.studies import intervention, law_frequency, replace_law

    sft = tmp_path / "sft.jsonl"
    sft.write_text("".join(json.dumps({"law": n}) + "\n" for n in ["A", "B", "A"]))
    assert law_frequency(str(sft)) == {"A": 2, "B": 1}

    menu = [Option("A", "explore current room", Command(T.Skill.EXPLORE)),
            Option("B", "send a message: I take the kitchen", Command(T.Skill.SEND_MESSAGE, text="I take the kitchen"))]

    def model(request):  # talks when its laws ask for a plan, else explores; varies with the seed
        text = request.messages[-1][1]
        if "Begin with a Plan" in text and request.seed % 4:
            return "Thought: Begin with a Plan says to propose a plan.\nAction: B"
        return "Thought: Prioritize Immediate Action.\nAction: A"

    laws = [Law("Begin with a Plan", "Propose a plan first."), Law("Divide the Rooms", "Split the rooms.")]
    before = intervention(ScriptedBackend(model), laws, "obs\nA. explore current room", menu, n=20)
    swapped = replace_law(laws, "Begin with a Plan", Law("Prioritize Immediate Action", "Act now."))
    after = intervention(ScriptedBackend(model), swapped, "obs", menu, n=20)
    assert before.share("send a message") == 0.75 and after.share("send a message") == 0.0
    assert before.cited["Begin with a Plan"] == 15 and after.cited["Prioritize Immediate Action"] == 20
    with pytest.raises(ValueError, match="no law named 'Nope'"):
        replace_law(laws, "Nope", laws[0])
    # Regression: a constrained planner gets the state's menu as its allowed answers (they were missing).
    from llawco.inference import LLawCoPlanner

    constrained = LLawCoPlanner(law_set=laws, constrained=True)
    pick_last = ScriptedBackend(lambda r: r.allowed[-1] if r.allowed else "no menu")
    assert intervention(pick_last, laws, "obs", menu, n=3, planner=constrained).actions == {menu[-1].text: 3}


def test_law_stability_tools(tmp_path, traces):
    from llawco.studies import first_step_agreement, law_sets_side_by_side

    save_laws(str(tmp_path / "s0.yaml"), LAWS)
    save_laws(str(tmp_path / "s1.yaml"), LAWS[:1])
    table = law_sets_side_by_side([str(tmp_path / "s0.yaml"), str(tmp_path / "s1.yaml")])
    assert "| 1 | Prioritize Containers | Prioritize Containers |" in table and "| 2 | Divide the Rooms |  |" in table
    assert first_step_agreement([traces, traces]) == {(0, 1): 1.0}


def _law_following_model(request):
    """A scripted law planner: cites the first law of its prompt; fetches containers when a law says so."""
    text = request.messages[-1][1]
    names = [line[2:].split(":", 1)[0] for line in text.splitlines() if line.startswith("- ")]
    letter = "A"
    if "Prioritize Containers" in text:
        for line in text.splitlines():
            if ". go grasp container" in line:
                letter = line.split(".", 1)[0]
                break
    return f"Thought: {names[0] if names else 'none'} applies.\nAction: {letter}"


def test_ablation_runner_table_plots_and_studies(tmp_path, traces):
    from agents.llm.scripted import ScriptedBackend
    from llawco import ablate
    from llawco.pipeline import load_pipeline_config, run

    evaluate = {"name": "e", "split": "tdw24-test", "episodes": 3, "batch_size": 3, "style": "compact",
                "agents": [{"planner": "llawco", "backend": "m"}, {"planner": "heuristic"}],
                "backends": {"m": {"type": "scripted"}}, "world": {"max_frames": 400, "move_frames": 6}}
    (tmp_path / "eval.yaml").write_text(yaml.safe_dump(evaluate))
    save_laws(str(tmp_path / "manual.yaml"), [Law("Prioritize Containers", "Fetch a container first.")])
    pipe = {"name": "t", "run_dir": str(tmp_path / "run"), "traces": traces, "tau": 0.5, "k": 5,
            "analyst": {"kind": "rules", "max_breaks": 10}, "manual_laws": str(tmp_path / "manual.yaml"),
            "eval": {"config": str(tmp_path / "eval.yaml")},
            "ablate": {"variants": ["full", "no_sft", "no_laws", "manual_laws", "manual_laws_inf", "mixed_laws"],
                       "k": [3, 5], "seeds": [1], "study_queries": 4,
                       "planners": ["react", "roco", "coela", "commpartnr"]}}
    (tmp_path / "pipe.yaml").write_text(yaml.safe_dump(pipe))
    cfg = load_pipeline_config(str(tmp_path / "pipe.yaml"))
    backends = {"m": ScriptedBackend(_law_following_model)}
    run(cfg, backends=backends)
    results = ablate.run(cfg, backends=backends, progress=False)
    assert results["packages"]["torch"] and results["machine"]["arch"]  # what the numbers depend on
    v = results["variants"]
    assert list(v) == ["full", "no_sft", "no_laws", "manual_laws", "manual_laws_inf", "mixed_laws", "k3", "k5", "seed1",
                       "planner_react", "planner_roco", "planner_coela", "planner_commpartnr"]
    # The second table: each planner played the backbone's seat on the same episodes, beside LLawCo.
    for name in ("react", "roco", "coela", "commpartnr"):
        with open(os.path.join(v[f"planner_{name}"]["eval"], "results.json")) as f:
            assert json.load(f)["config"]["agents"][0]["planner"] == name
        assert v[f"planner_{name}"]["transport_rate"]["paired"] == 3
    first, _, planners = results["table"].partition("**The planners on the same CPU backbone**")
    assert "RoCo" not in first and "| RoCo (backbone) | 3 |" in planners and "| LLawCo (Full) | 3 |" in planners
    assert v["full"]["transport_rate"]["diff"] is None
    # Without SFT in this config, w/o SFT is Full again: the paired difference is exactly zero.
    assert v["no_sft"]["transport_rate"]["diff"] == 0.0 and v["no_sft"]["transport_rate"]["paired"] == 3
    assert v["k5"]["run_dir"] == cfg["run_dir"] and v["manual_laws_inf"]["run_dir"] == cfg["run_dir"]
    with open(os.path.join(v["no_laws"]["eval"], "results.json")) as f:
        assert json.load(f)["config"]["agents"][0]["planner"] == "react"
    out = tmp_path / "run" / "ablations"
    md = (out / "ablations.md").read_text()
    assert "| LLawCo (Full) | 3 |" in md and "Δ" in md and "| w/ Manual Laws | 3 |" in md
    assert (out / "ablations.png").stat().st_size > 1000 and (out / "k_sweep.png").stat().st_size > 1000
    studies = results["studies"]
    assert set(studies["first_step_agreement"]) == {"full vs seed1"}
    assert sum(studies["intervention"]["original"]["actions"].values()) == 4
    assert sum(studies["intervention"]["no_laws"]["actions"].values()) == 4  # the no-law baseline
    assert studies["intervention"]["no_laws"]["cited"] == {"none": 4}
    thoughts = studies["thoughts"]
    assert set(thoughts) == set(v) and thoughts["full"]["answers"] > 0
    assert thoughts["full"]["truncated"] == 0 and "citing" not in thoughts["no_laws"]
    assert "truncated" not in thoughts["no_laws"]  # a ReAct answer has no thought to truncate
    assert len(results["config_hash"]) == 16 and "config hash" in md and "## Thoughts in the evaluations" in md
    behaviour = studies["behaviour"]  # the reflected agents' decisions per episode, every row
    assert set(behaviour) == set(v) and behaviour["full"]["episodes"] == 3
    assert "## What the reflected agents decided, per episode" in md and "| full | " in md
    assert sum(behaviour["no_laws"]["per_episode"].values()) > 0
    assert studies["intervention"]["law"] and studies["intervention"]["by"] == "Prioritize Containers"
    assert load_laws(str(out / "manual_laws" / "laws.yaml")) == load_laws(str(tmp_path / "manual.yaml"))
    mixed = stages.read_jsonl(str(out / "mixed_laws" / "reasons.jsonl"))
    assert any(not r["failed"] for r in mixed) and any(r["failed"] for r in mixed)
    again = ablate.run(cfg, backends=backends, progress=False)  # everything cached: the same table
    assert again["table"] == results["table"]
    # Regression: a cached rerun reported its own second as each row's wall time; it keeps the build's.
    assert {k: r["seconds"] for k, r in again["variants"].items()} == {k: r["seconds"] for k, r in v.items()}
    assert all(os.path.exists(os.path.join(r["eval"], "row_seconds.json")) for r in v.values())


def test_paired_differences_to_full():
    from llawco.ablate import summarize

    full = {"a": {"transport_rate": 0.5, "success": 0}, "b": {"transport_rate": 1.0, "success": 1}}
    other = {"a": {"transport_rate": 0.7, "success": 1}, "b": {"transport_rate": 1.0, "success": 1},
             "c": {"transport_rate": 0.0, "success": 0}}
    s = summarize({"full": full, "other": other})
    assert s["other"]["transport_rate"]["paired"] == 2  # episode c has no partner in Full
    assert abs(s["other"]["transport_rate"]["diff"] - 0.1) < 1e-9
    assert s["other"]["success"]["diff"] == 0.5 and s["other"]["transport_rate"]["n"] == 3


def test_ablation_config_errors(tmp_path):
    from llawco.ablate import ablate_config

    from llawco.pipeline import validate_pipeline_config

    base = {"run_dir": str(tmp_path), "eval": {"config": "x.yaml"}, "traces": str(tmp_path)}
    with pytest.raises(ValueError, match="ablate.variants.0: Input should be 'population', 'base', 'full', 'no_sft'"):
        validate_pipeline_config({**base, "ablate": {"variants": ["w/o everything"]}})
    with pytest.raises(ValueError, match="manual_laws"):
        ablate_config(validate_pipeline_config({**base, "ablate": {"variants": ["manual_laws"]}}))
    with pytest.raises(ValueError, match="ablate.k.0: Input should be greater than 0"):
        validate_pipeline_config({**base, "ablate": {"variants": ["full"], "k": [0]}})
    with pytest.raises(ValueError, match="ablate.planners.0: Input should be 'react', 'roco', 'coela' or 'commpartnr'"):
        validate_pipeline_config({**base, "ablate": {"planners": ["llawco"]}})
    with pytest.raises(ValueError, match="ablate.kk: unknown key"):
        validate_pipeline_config({**base, "ablate": {"kk": [1]}})
    with pytest.raises(ValueError, match="sft.rnak: unknown key"):
        validate_pipeline_config({**base, "sft": {"rnak": 4}})
    with pytest.raises(ValueError, match="backbone.model.hiden: unknown key"):
        validate_pipeline_config({**base, "backbone": {"model": {"hiden": 4}}})
    with pytest.raises(ValueError, match="give 'traces'"):
        validate_pipeline_config({"run_dir": str(tmp_path)})
    with pytest.raises(ValueError, match="ablate.variants: no_thought_loss changes the sft section, and this config "
                                         "has none"):
        ablate_config(validate_pipeline_config({**base, "ablate": {"variants": ["no_thought_loss"]}}))


def test_the_thought_out_of_the_loss_variant_is_full_with_one_sft_key_changed(tmp_path):
    """A variant that changes a section's key keeps the section's other keys, and trains its own adapter."""
    from llawco.ablate import variant_configs
    from llawco.pipeline import _sft_settings, validate_pipeline_config

    cfg = validate_pipeline_config({"run_dir": str(tmp_path), "eval": {"config": "x.yaml"}, "traces": str(tmp_path),
                                    "sft": {"lora": False, "max_steps": 240, "learning_rate": 1e-4},
                                    "ablate": {"variants": ["full", "no_thought_loss"]}})
    rows = variant_configs(cfg)
    full, variant = rows["full"][1], rows["no_thought_loss"][1]
    assert rows["no_thought_loss"][0] == "Full, thought out of the loss"
    assert variant["sft"] == {**full["sft"], "thought_loss": False}
    assert {k: v for k, v in variant.items() if k not in ("sft", "run_dir")} == \
        {k: v for k, v in full.items() if k not in ("sft", "run_dir")}
    assert _sft_settings(variant) == {**_sft_settings(full), "thought_loss": False}  # its own adapter's key


def test_options_added_at_their_defaults_keep_the_committed_studys_hashes_and_keys(tmp_path):
    """The config hash written beside the committed study still names the config that made it, and an SFT
    option at its default stays out of the adapter's and the backbone's keys."""
    from llawco import pipeline
    from llawco.ablate import config_hash

    for config, made in (("configs/llawco/cpu_study.yaml", "docs/cpu_study/ablations.json"),
                         ("configs/llawco/cpu_study_quick.yaml", "docs/cpu_study/quick/ablations.json")):
        with open(made) as f:
            assert config_hash(pipeline.load_pipeline_config(config)) == json.load(f)["config_hash"]
    cfg = pipeline.load_pipeline_config("configs/llawco/cpu_study.yaml", [f"run_dir={tmp_path}"])
    assert cfg["sft"]["thought_loss"] is True and cfg["backbone"]["sft"]["thought_loss"] is True
    assert "thought_loss" not in pipeline._sft_settings(cfg)
    assert "thought_loss" not in pipeline.backbone_settings(cfg["backbone"])["sft"]
    off = pipeline.load_pipeline_config("configs/llawco/cpu_study.yaml",
                                        [f"run_dir={tmp_path}", "sft.thought_loss=false", "backbone.sft.thought_loss=false"])
    assert pipeline._sft_settings(off)["thought_loss"] is False
    assert pipeline.backbone_settings(off["backbone"])["sft"]["thought_loss"] is False
    assert config_hash(off) != config_hash(cfg)


def test_imitation_rows_answer_with_an_option_of_their_menu(traces):
    from llawco.backbone import imitation_rows

    rows = imitation_rows(traces, "texts")
    assert len(rows) > 20
    for r in rows:
        system, user, answer = (m["content"] for m in r["messages"])
        assert any(line.endswith(". " + answer) for line in user.splitlines()), answer
        assert "Answer with one option, written exactly as in the list of options." in user
    letters = imitation_rows(traces, "letters", max_examples=10, seed=3)
    assert len(letters) == 10 and all(r["messages"][2]["content"].isalpha() for r in letters)
    assert letters == imitation_rows(traces, "letters", max_examples=10, seed=3)


def test_backbone_law_rows_follow_the_room_fact_rule(traces):
    """`backbone.room_fact: here`: the law-format rows cite the exploring law before explores and before
    leaving a fully seen room, with the `here:` line's word as the fact (the thoughts SFT then teaches)."""
    import re

    from llawco.analysts import RULE_LAWS
    from llawco.backbone import BackboneConfig, imitation_rows
    from llawco.laws import Law

    laws = [Law(*RULE_LAWS[p]) for p in ("re_explore", "wander", "no_container", "invalid")]
    here = imitation_rows(traces, "texts", law_share=1.0, laws=laws, room_fact="here")
    left = imitation_rows(traces, "texts", law_share=1.0, laws=laws)
    cited = collections.Counter()
    for r in here:
        user, answer = r["messages"][1]["content"], r["messages"][2]["content"]
        if not answer.startswith("Thought: Remember Explored Rooms"):
            continue
        status = re.search(r"^here: [^\n]*?\) (all|part|none):", user, re.M).group(1)
        thought, action = answer.split("\nAction: ")
        assert thought.endswith(f"| here {status}")
        cited[(status == "all", action.split(" ")[0])] += 1
    assert cited[(False, "explore")] and cited[(True, "go")], cited
    assert all(not a.split("\nAction: ")[1].startswith("go") for a in
               (r["messages"][2]["content"] for r in left) if a.startswith("Thought: Remember Explored Rooms"))
    assert BackboneConfig().room_fact == "left"
    with pytest.raises(ValueError, match="room_fact"):
        BackboneConfig.model_validate({"room_fact": "there"})


def test_backbone_law_rows_follow_the_thought_order(traces):
    """`backbone.thoughts: fact_first`: the law-format rows write `<fact> | <law>`, and `law` the law's name
    alone, the same rows otherwise (same draws, same laws cited); the default leaves the rows, and the
    cache key, as they were."""
    from llawco.analysts import RULE_LAWS
    from llawco.backbone import ADDED_AT_DEFAULT, BackboneConfig, imitation_rows
    from llawco.laws import Law

    laws = [Law(*RULE_LAWS[p]) for p in ("re_explore", "wander", "no_container", "invalid")]
    first = imitation_rows(traces, "texts", law_share=1.0, laws=laws, room_fact="here", thoughts="fact_first")
    plain = imitation_rows(traces, "texts", law_share=1.0, laws=laws, room_fact="here")
    named = imitation_rows(traces, "texts", law_share=1.0, laws=laws, room_fact="here", thoughts="law")
    assert imitation_rows(traces, "texts", law_share=1.0, laws=laws, room_fact="here", thoughts="short") == plain
    flipped = 0
    for a, b, c in zip(first, plain, named):
        assert a["messages"][:2] == b["messages"][:2] == c["messages"][:2]
        fa, fb, fc = (r["messages"][2]["content"] for r in (a, b, c))
        if not fb.startswith("Thought: "):
            assert fa == fb == fc
            continue
        (law, fact), rest = fb.split("\nAction: ", 1)[0][len("Thought: "):].split(" | "), fb.split("\nAction: ", 1)[1]
        assert fa == f"Thought: {fact} | {law}\nAction: {rest}"
        assert fc == f"Thought: {law}\nAction: {rest}"
        flipped += 1
    assert flipped > 0
    assert BackboneConfig().thoughts == ADDED_AT_DEFAULT["thoughts"] == "short"
    with pytest.raises(ValueError, match="thoughts"):
        BackboneConfig.model_validate({"thoughts": "backwards"})


def test_backbone_law_rows_cite_the_law_their_prompt_lists_under_law_choice_drawn(traces):
    """`backbone.law_choice: drawn`: a law-format row cites the law of its drawn subset that bears on the
    action, so an explore cites Remember Explored Rooms when Divide the Rooms is not listed (as in SFT on
    a law set without it) and Divide the Rooms when it is; under `pool` an explore always cites Divide
    the Rooms, the pool's first law for it. Every cited law is one the row's prompt lists."""
    from llawco.analysts import RULE_LAWS, relevant_law
    from llawco.backbone import ADDED_AT_DEFAULT, BackboneConfig, imitation_rows
    from llawco.laws import Law, cited_law

    pool = [Law(*RULE_LAWS[p]) for p in ("redundant_explore", "re_explore", "wander", "no_container", "invalid")]
    drawn = imitation_rows(traces, "texts", law_share=1.0, laws=pool, room_fact="status", law_choice="drawn")
    by_pool = imitation_rows(traces, "texts", law_share=1.0, laws=pool, room_fact="status")
    assert by_pool == imitation_rows(traces, "texts", law_share=1.0, laws=pool, room_fact="status", law_choice="pool")
    before_explores = {"drawn": collections.Counter(), "pool": collections.Counter()}
    for kind, rows in (("drawn", drawn), ("pool", by_pool)):
        for r in rows:
            user, answer = r["messages"][1]["content"], r["messages"][2]["content"]
            if not answer.startswith("Thought: "):
                assert "Laws to follow" not in user
                continue
            listed = [l for l in pool if f"- {l.name}: " in user]
            thought, action = answer[len("Thought: "):].split("\nAction: ")
            law = cited_law(thought, listed)
            assert law is not None and law == relevant_law(action, listed, user), (thought, user)
            if action.startswith("explore"):
                before_explores[kind][law.name] += 1
    assert before_explores["drawn"]["Remember Explored Rooms"] and before_explores["drawn"]["Divide the Rooms"]
    assert set(before_explores["pool"]) == {"Divide the Rooms"}
    assert BackboneConfig().law_choice == ADDED_AT_DEFAULT["law_choice"] == "pool"
    with pytest.raises(ValueError, match="law_choice"):
        BackboneConfig.model_validate({"law_choice": "any"})


def test_backbone_law_rows_under_state_laws_follow_each_state_law_with_its_action(traces):
    """`backbone.state_laws: true`: the pool holds one law per state where a law's action turns on a state,
    and a row cites such a law only in its state and only before its action, so that the name the
    backbone writes is the choice (one Remember Explored Rooms before explores and before leaving fully
    seen rooms was written, with the true fact, before explores of fully seen rooms)."""
    from llawco.analysts import RULE_LAWS, law_holds
    from llawco.backbone import ADDED_AT_DEFAULT, BackboneConfig, imitation_rows, law_pool
    from llawco.laws import cited_law

    pool = law_pool(state_laws=True)
    names = [l.name for l in pool]
    assert "Remember Explored Rooms" not in names and "Carry Full Loads" not in names
    assert names.index("Leave Explored Rooms") + 1 == names.index("Explore Unfinished Rooms")
    assert len(pool) == len(RULE_LAWS) + 2 and [l.name for l in law_pool()] == [n for n, _ in RULE_LAWS.values()]
    action_of = {"Leave Explored Rooms": "go to ", "Explore Unfinished Rooms": "explore ",
                 "Fill Your Hands First": "go grasp target ", "Deliver Full Loads": "transport "}
    cited = collections.Counter()
    for r in imitation_rows(traces, "texts", law_share=1.0, laws=pool, room_fact="status", law_choice="drawn"):
        user, answer = r["messages"][1]["content"], r["messages"][2]["content"]
        if not answer.startswith("Thought: "):
            continue
        thought, action = answer[len("Thought: "):].split("\nAction: ")
        law = cited_law(thought, [l for l in pool if f"- {l.name}: " in user])
        assert law is not None and law_holds(law, user), (thought, user)
        if law.name in action_of:
            assert action.startswith(action_of[law.name]), (thought, action)
            cited[law.name] += 1
    assert set(cited) == set(action_of), cited
    assert BackboneConfig().state_laws is ADDED_AT_DEFAULT["state_laws"] is False


def test_backbone_learns_from_scratch_end_to_end(tmp_path, traces):
    """A tiny backbone built by behaviour cloning loads and plays through the harness (no quality claim)."""
    from llawco import backbone

    cfg = backbone.BackboneConfig.model_validate(
        {"max_examples": 24, "model": {"episodes": 2, "rounds": 3, "hidden": 32, "layers": 2, "vocab_size": 600},
         "sft": {"max_steps": 3, "batch_size": 4, "max_length": 768}}).model_dump()
    assert cfg["sft"]["prompt_loss_weight"] == 0.5  # the backbone's defaults under what is given
    model = backbone.build(cfg, traces, str(tmp_path / "bb"))
    rows = json.loads((tmp_path / "bb" / "training_rows.json").read_text())
    assert rows["rows"] == 24 and rows["max_length"] == 768 and 0 <= rows["cut"] <= 24
    evaluate = {"name": "bb", "split": "tdw24-test", "episodes": 2, "batch_size": 2, "style": "compact",
                "agents": [{"planner": "react", "backend": "m", "options": {"constrained": True, "answers": "texts"}},
                           {"planner": "heuristic"}],
                "backends": {"m": {"type": "hf", "model": "unused", "allowed_decoding": "greedy"}},
                "world": {"max_frames": 300, "move_frames": 6}, "sampling": {"temperature": 0.0}}
    (tmp_path / "eval.yaml").write_text(yaml.safe_dump(evaluate))
    results = backbone.evaluate({**cfg, "eval": {"config": str(tmp_path / "eval.yaml")}}, model, str(tmp_path / "ev"))
    assert results["statuses"]["backend_error"] == 0
    assert results["summary"]["Total"]["parse_failures"]["mean"] == 0.0  # decoding stays on the menu
    from llawco.pipeline import validate_pipeline_config

    with pytest.raises(ValueError, match="backbone.epochs: unknown key"):
        validate_pipeline_config({"traces": str(tmp_path), "backbone": {"epochs": 3}})


def test_tuned_adapters_are_registered_with_served_models(tmp_path):
    """With `register_adapters`, the eval asks vLLM for the adapter by its LoRA name after loading it
    through `/v1/load_lora_adapter` (a loopback stand-in records the call)."""
    import http.server
    import threading

    from llawco.pipeline import adapter_name, eval_config, register_adapter

    calls = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass

        def do_POST(self):
            calls.append((self.path, json.loads(self.rfile.read(int(self.headers["Content-Length"])))))
            self.send_response(200 if len(calls) == 1 else 400)
            self.end_headers()
            self.wfile.write(b"" if len(calls) == 1 else b"The lora adapter is already loaded")

    srv = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{srv.server_address[1]}/v1"
    try:
        tuned = str(tmp_path / "sft-cache" / "abc123")
        assert register_adapter(url, tuned) == adapter_name(tuned) == "llawco-abc123"
        assert register_adapter([url], tuned) == "llawco-abc123"  # already loaded: fine
    finally:
        srv.shutdown()
    assert calls[0][0] == "/v1/load_lora_adapter" and calls[0][1]["lora_path"].endswith("abc123/adapter")
    (tmp_path / "eval.yaml").write_text(yaml.safe_dump({
        "agents": [{"planner": "llawco", "backend": "v"}, {"planner": "heuristic"}],
        "backends": {"v": {"type": "openai", "model": "Base/Model"}}}))
    cfg = {"run_dir": str(tmp_path), "eval": {"config": str(tmp_path / "eval.yaml")}, "answers": "letters",
           "with_laws": True, "rag": False, "inference_laws": None, "eval_dir": None, "backbone": None,
           "sft": {"lora": True}}
    assert eval_config(cfg, None, tuned)["backends"]["v"]["model"] == "llawco-abc123"
    assert eval_config({**cfg, "sft": None}, None, None)["backends"]["v"]["model"] == "Base/Model"


def test_cached_stages_ignore_run_metadata_of_a_trace_folder(tmp_path, capsys):
    """Regression: every resumed collection rewrites results.json (git revision, versions); that must not
    invalidate the stages that read the traces (it once retrained a backbone). New episodes must."""
    traces = tmp_path / "traces"
    traces.mkdir()
    (traces / "traces-00000.jsonl").write_text('{"episode_id": "a"}\n')
    (traces / "results.json").write_text('{"git_revision": "1"}')
    built = []
    out = str(tmp_path / "artifact.jsonl")

    def build():
        built.append(1)
        (tmp_path / "artifact.jsonl").write_text("x")

    assert stages.cached_stage(out, [str(traces)], {"k": 5}, build)
    (traces / "results.json").write_text('{"git_revision": "2"}')
    (traces / "results.md").write_text("table")
    assert not stages.cached_stage(out, [str(traces)], {"k": 5}, build)
    (traces / "traces-00001.jsonl").write_text('{"episode_id": "b"}\n')
    assert stages.cached_stage(out, [str(traces)], {"k": 5}, build) and len(built) == 2
    err = capsys.readouterr().err.splitlines()  # each stage says its time, or that it was skipped
    assert err[1] == "[artifact.jsonl: skipped, inputs and settings unchanged]"
    assert err[0].startswith("[artifact.jsonl: ") and err[0].endswith(" s]") and err[2].endswith(" s]")


def test_reflect_with_nothing_retained_is_a_clear_error(tmp_path, traces):
    from llawco.traces import load_records

    save_laws(str(tmp_path / "laws.yaml"), LAWS)
    rows = [{"episode_id": r.episode_id, "aligned": False, "reason": "breaks"} for r in load_records(traces)]
    stages._write_jsonl(str(tmp_path / "kept.jsonl"), rows)
    with pytest.raises(ValueError, match="no SFT examples from 0 retained episodes.*max_breaks"):
        stages.reflect(traces, str(tmp_path / "laws.yaml"), str(tmp_path / "kept.jsonl"), str(tmp_path / "sft.jsonl"),
                       RulesAnalyst())
    assert not (tmp_path / "sft.jsonl").exists()  # no half artifact that a later run would take as done


def test_a_written_out_message_is_answered_by_its_text():
    """Regression (schema 2): a message written as the answer (no letter on the menu) was dropped from the
    imitation and SFT data; the parser reads `send a message: ...` as such, so that is its answer."""
    from jaxworld.trace import Choice, Command, DecisionRecord

    said = DecisionRecord(0, 0, 0, "commpartnr", Choice(None, "send a message: I take the kitchen",
                                                        Command("send_message", text="I take the kitchen")))
    waited = DecisionRecord(0, 1, 5, "react", Choice(None, "wait", Command("wait")))
    picked = DecisionRecord(0, 2, 9, "react", Choice("B", "explore current room <Office> (4000)", Command("explore")))
    for answers in ("letters", "texts"):
        assert stages.answer_of(said, answers) == "send a message: I take the kitchen"
        assert stages.answer_of(waited, answers) is None
    assert stages.answer_of(picked, "letters") == "B"
    assert stages.answer_of(picked, "texts") == "explore current room <Office> (4000)"


def test_the_report_says_how_many_training_rows_max_length_cut():
    """Prompts longer than SFT's max_length lose their first tokens in training but not in evaluation:
    the report says so for every trained row."""
    from llawco.ablate import report_markdown

    cut = {"rows": 8, "cut": 2, "longest": 900, "max_length": 768}
    md = report_markdown("q", "| a |", {"thoughts": {"full": {"answers": 3, "truncated": 0, "citing": 3,
                                                              "training_rows": cut},
                                                     "population": {"answers": 0}}})
    assert "| full | 3 | 0 | 3 | 2 of 8 (longest 900, max_length 768) |" in md
    assert "| population | 0 | — | — | — |" in md


def test_menu_dropout_keeps_the_choice_and_leaves_other_rows_alone(traces):
    """`backbone.menu_dropout`: a drawn share of rows shows a shorter menu, relettered in order, that still
    lists the option chosen; the rows without it are byte for byte those of the config before the option."""
    import random
    import re

    from llawco.backbone import BackboneConfig, drop_options, imitation_rows

    plain = imitation_rows(traces, "texts")
    assert imitation_rows(traces, "texts", menu_dropout=0.0) == plain
    dropped = imitation_rows(traces, "texts", menu_dropout=1.0)
    assert len(dropped) == len(plain)
    shorter = 0
    for a, b in zip(plain, dropped):
        ua, ub = a["messages"][1]["content"], b["messages"][1]["content"]
        menu_a = re.findall(r"^[A-Z]+\. (.*)$", ua, re.M)
        menu_b = re.findall(r"^[A-Z]+\. (.*)$", ub, re.M)
        answer = b["messages"][2]["content"]
        assert answer == a["messages"][2]["content"] and answer in menu_b
        assert [t for t in menu_a if t in menu_b] == menu_b  # a subsequence, in the menu's order
        letters = re.findall(r"^([A-Z]+)\. ", ub, re.M)
        assert letters == [chr(65 + i) for i in range(len(letters))]
        shorter += len(menu_b) < len(menu_a)
        assert len(menu_b) >= 2 or len(menu_a) < 3
    assert shorter > len(plain) // 2
    # With letter answers the answer is the chosen option's new letter.
    for r in imitation_rows(traces, "letters", menu_dropout=1.0, max_examples=20):
        user, letter = r["messages"][1]["content"], r["messages"][2]["content"]
        assert re.search(rf"^{letter}\. ", user, re.M)
    menu = "A. go to <Kitchen> (2000)\nB. explore current room <Bedroom> (3000)\nC. send a message: <your message>"
    prompt, letter = drop_options("here: <Bedroom> (3000) all: -\noptions:\n" + menu, menu, "B", random.Random(0))
    assert letter in "AB" and prompt.endswith(f"{letter}. explore current room <Bedroom> (3000)") is (letter == "B")
    assert drop_options("no menu at the end", menu, "B", random.Random(0)) is None
    assert drop_options("x\n" + menu, menu, "Z", random.Random(0)) is None  # the letter is not on the menu
    with pytest.raises(ValueError, match="menu_dropout"):
        BackboneConfig.model_validate({"menu_dropout": 1.5})


def test_behaviour_counts_re_explores_and_loops(tmp_path, traces):
    """The ablation's behaviour table: explores of rooms explored before, and those right after the same
    room's explore, per episode of the seats asked."""
    from jaxworld.trace import Choice, Command, DecisionRecord, EpisodeRecord, TraceWriter
    from llawco.studies import behaviour_counts

    def dec(agent, i, skill, room, arg0=0):
        return DecisionRecord(agent, i, 10 * i, "x", Choice("A", skill, Command(skill, arg0)), truth={"room": room})

    # Alice: explore 1, explore 1 (loop), go 2, explore 2, explore 1 (re-explore, no loop); Bob: explore 1.
    decisions = [dec(0, 0, "explore", 1), dec(0, 1, "explore", 1), dec(1, 0, "explore", 1), dec(0, 2, "go_to", 2, 2),
                 dec(0, 3, "explore", 2), dec(0, 4, "explore", 1), dec(0, 5, "transport", 1)]
    rec = EpisodeRecord("e0", "h", 1, {}, ["a", "b"], "done", {}, decisions)
    folder = str(tmp_path / "eval")
    with TraceWriter(folder) as w:
        w.write(rec)
        w.write(EpisodeRecord("e1", "h", 1, {}, ["a", "b"], "done", {}, [dec(0, 0, "send_message", 1)]))
    alice = behaviour_counts(folder, [0])
    assert alice["episodes"] == 2
    assert alice["per_episode"] == {"explores": 2.0, "re_explores": 1.0, "loops": 0.5, "goes": 0.5, "grasps": 0.0,
                                    "puts": 0.0, "transports": 0.5, "messages": 0.5}
    assert behaviour_counts(folder)["per_episode"]["explores"] == 2.5  # Bob's first explore is no re-explore
    assert behaviour_counts(folder)["per_episode"]["re_explores"] == 1.0
    real = behaviour_counts(traces)["per_episode"]
    assert 0 <= real["loops"] <= real["re_explores"] <= real["explores"] and real["transports"] > 0


def test_explore_status_reaches_every_traced_menu(explore_status_traces):
    """`explore_status: true` in an eval config: the JAX seats' traced prompts and choices name the room's
    status on the explore option; left at its default it leaves the config's hash as it was."""
    import re

    from agents.config import validate_eval_config
    from agents.results import config_hash
    from jaxworld.trace import load_records

    cfg = explore_status_traces
    explores = 0
    for rec in load_records(cfg["output"]):
        for d in rec.decisions:
            here = re.search(r"^here: .*?\) (all|part|none):", d.prompt, re.M).group(1)
            word = {"all": "fully explored", "part": "partly explored", "none": "not explored"}[here]
            assert re.search(rf"^[A-Z]+\. explore current room <\w+> \(\d+\), {word}$", d.prompt, re.M)
            if d.command.skill == "explore":
                explores += 1
                assert d.choice.letter and d.choice.text.endswith(f", {word}")
    assert explores
    plain = validate_eval_config({k: v for k, v in cfg.items() if k != "explore_status"})
    assert plain["explore_status"] is False
    assert config_hash(plain) == config_hash({k: v for k, v in plain.items() if k != "explore_status"})
    assert config_hash(validate_eval_config(cfg)) != config_hash(plain)


def test_every_shipped_config_validates():
    """Each config under configs/ loads and validates (a key renamed in code must not strand one)."""
    import glob

    from agents.config import load_config
    from llawco import pipeline

    root = os.path.join(os.path.dirname(__file__), "..", "configs")
    for path in sorted(glob.glob(os.path.join(root, "llawco", "*.yaml"))):
        cfg = pipeline.load_pipeline_config(path)
        for section in ("collect", "eval"):
            if cfg.get(section):
                load_config(cfg[section]["config"], list(cfg[section].get("overrides", [])))
    evals = sorted(glob.glob(os.path.join(root, "eval", "*.yaml")))
    assert evals
    for path in evals:
        load_config(path)
