"""The evaluation harness end to end: every planner, traces, results, resume, backends over HTTP."""

import json
import os
import re
import threading

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agents.config import load_config, validate_eval_config
from agents.harness import Harness
from agents.llm.base import BackendError
from agents.llm.hf import HFBackend
from agents.llm.scripted import ScriptedBackend
from agents.serve import make_server
from jaxworld import types as T
from jaxworld.trace import SCHEMA, load_records
from jaxworld.config import apply_overrides

WORLD = {"max_frames": 600, "move_frames": 6}  # short, quick episodes: every harness test shares this world (one compile)


def smart(request):
    """A scripted model: grasp the first object on offer, else go to a room; CoELA/RoCo talk."""
    text = request.messages[-1][1]
    if text.rstrip().endswith("Message:"):
        return "I will search the rooms on the left."
    first = "frame 0/" in text
    ready = re.findall(r"^([A-Z]+)\. send a message: (?!<your message>)", text, re.M)
    if first and ready:
        return ready[0]
    if first and "send a message: <your message>" in text:
        return "send a message: hello partner"
    grasp = re.findall(r"^([A-Z]+)\. go grasp", text, re.M)
    if grasp:
        return f"Thought: take it.\nAction: {grasp[0]}"
    return "A"


def config(tmp_path, planner, episodes=3, **extra):
    cfg = {"name": planner, "split": "tdw24-test", "episodes": episodes, "batch_size": 2, "style": "compact",
           "agents": [{"planner": planner, "backend": "m"}, {"planner": "heuristic"}], "world": WORLD,
           "output": str(tmp_path / planner), "sampling": {"temperature": 0.0, "max_tokens": 4}}
    cfg.update(extra)
    return cfg


@pytest.mark.parametrize("planner", ["react", "roco", "coela", "commpartnr"])
def test_every_planner_end_to_end_with_scripted_backend(tmp_path, planner):
    backend = ScriptedBackend(smart)
    results = Harness(config(tmp_path, planner), {"m": backend}).run(progress=False)
    assert sum(results["statuses"].values()) == 3
    assert "| " + planner + "+heuristic | Total | 3 |" in results["table"]
    recs = [json.loads(line) for f in sorted((tmp_path / planner).glob("traces-*.jsonl")) for line in open(f)]
    assert len(recs) == 3
    rec = recs[0]
    assert rec["schema"] == SCHEMA == 2 and rec["team"] == [planner, "heuristic"] and rec["status"] in ("completed", "frame_limit")
    llm = [d for d in rec["decisions"] if d["agent"] == 0]
    assert llm and all(d["prompt"] and d["parse_status"] for d in llm)
    assert any(d.get("result") for d in llm)
    # Schema 2: the menu asked on, the option chosen (letter, text, command), the run's world.
    assert all(d["menu"] and d["choice"]["text"] and d["choice"]["command"]["skill"] for d in llm)
    for d in llm:
        if d["choice"]["letter"] is not None:
            assert f"{d['choice']['letter']}. {d['choice']['text']}" in d["menu"]
    assert rec["world_version"] == T.WORLD_VERSION and rec["params"]["max_frames"] == WORLD["max_frames"]
    jax_seat = [d for d in rec["decisions"] if d["agent"] == 1]
    assert jax_seat and all(d["choice"]["text"] and d["menu"] is None for d in jax_seat)
    if planner in ("roco", "coela", "commpartnr"):
        assert results["summary"]["Total"]["messages"]["mean"] > 0
    if planner == "roco":
        assert [d["choice"]["command"]["skill"] for d in llm[:3]] == ["send_message"] * 3
        assert llm[0]["choice"]["text"].startswith("send a message: ") and llm[0]["choice"]["letter"] is None
        heard = [m for d in rec["decisions"] if d["agent"] == 0 for m in d["received"]]
        assert heard == []  # the heuristic partner never talks
    if planner in ("roco", "coela", "commpartnr"):
        said = [d for d in llm if d["choice"]["command"]["skill"] == "send_message"]
        assert said
    assert all(e["transport_rate"] == e["delivered"] / 10 for e in results["episodes"])  # exact, not float32
    results_json = json.loads((tmp_path / planner / "results.json").read_text())
    assert results_json["config_hash"] and results_json["packages"]["jax"] and results_json["packages"]["tokenizers"]
    assert results_json["machine"]["arch"] and results_json["machine"]["cpus"] >= 1
    assert (tmp_path / planner / "results.md").read_text().startswith(f"# {planner}")


def test_parse_failures_are_reasked_then_fall_back_and_counted(tmp_path):
    backend = ScriptedBackend(lambda r: "I refuse to choose.")
    results = Harness(config(tmp_path, "react", episodes=2), {"m": backend}).run(progress=False)
    rec = json.loads(next((tmp_path / "react").glob("traces-*.jsonl")).read_text().splitlines()[0])
    d = next(d for d in rec["decisions"] if d["agent"] == 0)
    assert d["fallback"] and d["reasks"] == 1 and d["choice"]["command"]["skill"] == "explore"
    assert d["choice"]["text"].startswith("explore current room <") and d["choice"]["letter"]
    assert results["summary"]["Total"]["parse_failures"]["mean"] > 0


class Flaky:
    """Scripted, but fails (as a backend error) from call `fail_at` on, until revived."""

    def __init__(self, fail_at):
        self.inner, self.fail_at, self.calls, self.name = ScriptedBackend(smart), fail_at, 0, "flaky"

    def generate(self, requests):
        self.calls += 1
        if self.fail_at is not None and self.calls >= self.fail_at:
            raise BackendError("server gone")
        return self.inner.generate(requests)


def test_resume_after_backend_errors_equals_an_uninterrupted_run(tmp_path):
    ref = Harness(config(tmp_path, "react", episodes=4, output=str(tmp_path / "ref")), {"m": Flaky(None)}).run(False)
    cfg = config(tmp_path, "react", episodes=4, output=str(tmp_path / "run"))
    first = Harness(cfg, {"m": Flaky(fail_at=6)}).run(progress=False)
    assert first["statuses"]["backend_error"] > 0
    again = Harness(cfg, {"m": Flaky(None)}).run(progress=False)
    assert again["statuses"]["backend_error"] == 0
    assert again["summary"] == ref["summary"]
    strip = lambda eps: sorted((e["episode_id"], e["delivered"], e["frames"], e["decisions"]) for e in eps)  # noqa: E731
    assert strip(again["episodes"]) == strip(ref["episodes"])
    # A third run has nothing left to do and writes no new shard.
    shards = len(list((tmp_path / "run").glob("traces-*.jsonl")))
    Harness(cfg, {"m": Flaky(fail_at=1)}).run(progress=False)
    assert len(list((tmp_path / "run").glob("traces-*.jsonl"))) == shards


def test_other_configs_refuse_to_mix(tmp_path):
    cfg = config(tmp_path, "react", episodes=1)
    Harness(cfg, {"m": ScriptedBackend(smart)}).run(progress=False)
    other = dict(cfg, seed=5)
    with pytest.raises(ValueError, match="another configuration"):
        Harness(other, {"m": ScriptedBackend(smart)}).run(progress=False)


def test_tiny_hf_model_plays_through_the_harness(tmp_path, tiny_model):
    backend = HFBackend(tiny_model, batch_size=8)
    for planner in ("react", "coela"):
        results = Harness(config(tmp_path, planner, episodes=2), {"m": backend}).run(progress=False)
        assert sum(results["statuses"].values()) == 2
        assert results["summary"]["Total"]["tokens"]["mean"] > 0


def test_openai_backend_against_agents_serve_with_a_server_stopped_mid_run(tmp_path, tiny_model):
    from agents.llm.openai_backend import OpenAIBackend

    hf = HFBackend(tiny_model, batch_size=8)
    srv = make_server(hf, port=0, model_name="tiny")
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{srv.server_address[1]}/v1"
    remote = OpenAIBackend("tiny", url, timeout=10, max_retries=2, backoff=0.01)

    class StopsMidRun:
        name = "remote"
        calls = 0

        def generate(self, requests):
            self.calls += 1
            if self.calls == 6:
                srv.shutdown()
                srv.server_close()
            return remote.generate(requests)

    ref = Harness(config(tmp_path, "react", episodes=3, output=str(tmp_path / "ref")), {"m": hf}).run(False)
    cfg = config(tmp_path, "react", episodes=3, output=str(tmp_path / "remote"))
    first = Harness(cfg, {"m": StopsMidRun()}).run(progress=False)
    assert first["statuses"]["backend_error"] > 0
    srv2 = make_server(hf, port=0, model_name="tiny")
    threading.Thread(target=srv2.serve_forever, daemon=True).start()
    remote2 = OpenAIBackend("tiny", f"http://127.0.0.1:{srv2.server_address[1]}/v1", timeout=10)
    again = Harness(cfg, {"m": remote2}).run(progress=False)
    srv2.shutdown()
    srv2.server_close()
    assert again["statuses"]["backend_error"] == 0
    assert again["summary"]["Total"]["transport_rate"] == ref["summary"]["Total"]["transport_rate"]
    assert again["summary"]["Total"]["decisions"] == ref["summary"]["Total"]["decisions"]


def test_config_errors_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="agents.0.planner: must be one of react, roco, coela, commpartnr, llawco"):
        validate_eval_config({"agents": [{"planner": "gpt"}]})
    with pytest.raises(ValueError, match="bogus: unknown key"):
        validate_eval_config({"bogus": 1})
    with pytest.raises(ValueError, match="style: Input should be 'full' or 'compact'"):
        validate_eval_config({"style": "tiny"})
    with pytest.raises(ValueError, match=r"batch_size: Input should be greater than or equal to 1 \(got -3\)"):
        validate_eval_config({"batch_size": -3})
    with pytest.raises(ValueError, match="seed: Input should be a valid integer"):
        validate_eval_config({"seed": "abc"})
    with pytest.raises(ValueError, match="world.move_fames: unknown world parameter"):
        validate_eval_config({"world": {"move_fames": 3}})
    with pytest.raises(ValueError, match="agents.0.backnd: unknown key"):
        validate_eval_config({"agents": [{"planner": "react", "backnd": "m"}]})
    with pytest.raises(ValueError, match="names backend 'nope'"):
        Harness({"agents": [{"planner": "react", "backend": "nope"}], "output": str(tmp_path)}, {})
    cfg = apply_overrides({"agents": [{"planner": "react"}], "sampling": {"temperature": 0.7}},
                          ["agents.0.planner=coela", "sampling.temperature=0", "world.max_frames=100"])
    assert cfg["agents"][0]["planner"] == "coela" and cfg["sampling"]["temperature"] == 0
    assert cfg["world"] == {"max_frames": 100}


CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


def test_shipped_configs_load_from_any_folder(tmp_path, monkeypatch):
    import glob

    monkeypatch.chdir(tmp_path)  # configs name other files relative to themselves
    for path in glob.glob(os.path.join(CONFIGS, "eval", "*.yaml")):
        cfg = load_config(path)
        assert cfg["agents"]
        if cfg["prompt_dir"]:
            assert os.path.isdir(cfg["prompt_dir"])


def test_shipped_llawco_configs_load_from_any_folder(tmp_path, monkeypatch):
    import glob

    from llawco.pipeline import load_pipeline_config

    from llawco.ablate import variant_configs
    from llawco.laws import load_laws

    monkeypatch.chdir(tmp_path)
    for path in glob.glob(os.path.join(CONFIGS, "llawco", "*.yaml")):
        cfg = load_pipeline_config(path)
        for section in ("collect", "eval"):
            if cfg[section]:
                assert load_config(cfg[section]["config"])
        assert cfg["k"] >= 1
        if cfg["manual_laws"]:
            assert load_laws(cfg["manual_laws"])
        if cfg["ablate"]:
            assert "full" in variant_configs(cfg)


def test_bounded_rounds_give_the_same_episodes(tmp_path):
    ref = Harness(config(tmp_path, "commpartnr", episodes=2, round_frames=None, output=str(tmp_path / "a")),
                  {"m": ScriptedBackend(smart)}).run(progress=False)
    short = Harness(config(tmp_path, "commpartnr", episodes=2, round_frames=5, output=str(tmp_path / "b")),
                    {"m": ScriptedBackend(smart)}).run(progress=False)
    assert ref["config_hash"] == short["config_hash"]
    key = lambda r: [(e["episode_id"], e["delivered"], e["frames"], e["decisions"], e["messages"]) for e in r["episodes"]]  # noqa: E731
    assert key(ref) == key(short)


def test_seat_options_are_part_of_the_config_hash(tmp_path):
    a = config(tmp_path, "react")
    b = config(tmp_path, "react")
    b["agents"][0]["options"] = {"sampling": {"temperature": 0.3}}
    ha, hb = Harness(a, {"m": ScriptedBackend(smart)}), Harness(b, {"m": ScriptedBackend(smart)})
    assert ha.config_hash != hb.config_hash
    assert hb.config["agents"][0]["options"] == {"sampling": {"temperature": 0.3}}  # not consumed
    assert hb.planners[0].sampling.temperature == 0.3


def test_planner_answers_letters_or_option_texts():
    from agents.planners import Decision, make_planner
    from jaxworld import types as T
    from jaxworld.text.menu import Command, Option
    from llawco.laws import Law

    menu = [Option("A", "explore current room <Office> (1000)", Command(T.Skill.EXPLORE)),
            Option("B", "transport objects I'm holding to the bed", Command(T.Skill.TRANSPORT))]
    d = Decision("e", 0, 0, "obs", 1)
    texts = make_planner("react", constrained=True, answers="texts")
    assert texts.allowed(menu) == tuple(o.text for o in menu)
    assert "written exactly as in the list" in texts.action_request(d, menu).messages[1][1]
    assert make_planner("react", constrained=True).allowed(menu) == ("A", "B")
    assert make_planner("react").allowed(menu) is None
    open_message = menu + [Option("C", "send a message: <your message>", Command(T.Skill.SEND_MESSAGE), (), True)]
    assert texts.allowed(open_message) is None  # the message text cannot be chosen from a list
    law = make_planner("llawco", law_set=[Law("Keep Moving", "Go.")], constrained=True, answers="texts")
    r = law.action_request(d, menu)
    assert r.allowed == tuple(o.text for o in menu) and r.answer_after == "Action:"
    assert "Action: <option>" in r.messages[1][1]
    with pytest.raises(ValueError, match="answers must be one of letters, texts"):
        make_planner("react", answers="numbers")


_TEMPLATE_PIECES = ["$observation", "${observation}", "$agent", "$answer_rule", "$$", "\x00", "observation", "\ue000",
                    "\ue001", "{", " ", "\n", "x"]


@settings(max_examples=80, deadline=None)
@example(observation="OBS", template="\x00observation$observation", agent=0)  # a marker's text next to the slot
@example(observation="OBS", template="A\x00observation\x00$observation B", agent=1)
@example(observation="$agent", template="$observation$observation", agent=2)
@given(observation=st.text(alphabet=st.sampled_from("ab $${}\n\x00\ue000observation"), max_size=40),
       template=st.lists(st.sampled_from(_TEMPLATE_PIECES), max_size=12).map("".join),
       agent=st.integers(0, 3))
def test_user_prompt_is_the_template_filled_in(tmp_path_factory, observation, template, agent):
    """user_prompt fills the template once per agent and joins each observation in: the text must be that
    of substituting it, for any template (none, one or several observation slots, next to NULs, `$`s and
    the private-use characters a marker could be) and any observation."""
    import string

    from agents.planners import make_planner

    prompts = tmp_path_factory.mktemp("prompts")
    for name, text in {"system": "sys", "react": template}.items():
        (prompts / f"{name}.txt").write_text(text, encoding="utf-8")
    for planner in (make_planner("react"), make_planner("react", prompt_dir=str(prompts))):
        want = string.Template(planner._action.template).safe_substitute(
            observation=observation, agent=agent, answer_rule=planner.answer_rule, answer_slot=planner.answer_slot)
        assert planner.user_prompt(observation, agent) == want
        assert planner.user_prompt(observation, agent) == want  # (the second call reads the cached parts)


def test_constrained_answers_come_from_each_decisions_own_menu(tmp_path):
    """Regression: the allowed answers of every request are the options of that agent's own menu (they once
    came from the last menu built in the round)."""
    seen = []

    def last_option(request):
        seen.append(all(f". {a}" in request.messages[-1][1] for a in request.allowed))
        return request.allowed[-1]

    cfg = {"name": "c", "split": "tdw24-test", "episodes": 4, "batch_size": 4, "style": "compact",
           "agents": [{"planner": "react", "backend": "s", "options": {"constrained": True, "answers": "texts"}},
                      {"planner": "heuristic"}], "world": {"max_frames": 300}, "output": str(tmp_path)}
    results = Harness(cfg, {"s": ScriptedBackend(last_option)}).run(progress=False)
    assert seen and all(seen)
    assert results["summary"]["Total"]["parse_failures"]["mean"] == 0.0


def test_backend_option_errors_name_the_field():
    from agents.config import build_backends

    with pytest.raises(ValueError, match=r"backends.m: unknown option\(s\) \['allowed_decodng'\]; allowed: .*allowed_decoding"):
        build_backends({"m": {"type": "hf", "model": "x", "allowed_decodng": "greedy"}})
    with pytest.raises(ValueError, match=r"backends.m: missing option\(s\) \['model'\]"):
        build_backends({"m": {"type": "openai"}})


def test_lanes_give_the_same_traces(tmp_path):
    """Stepping the batch in lanes (one steps while the other decides) changes nothing in any record."""
    def records(lanes):
        out = tmp_path / f"lanes{lanes}"
        cfg = config(tmp_path, "coela", episodes=5, batch_size=4, output=str(out), trace_prompts=True)
        results = Harness(cfg, {"m": ScriptedBackend(smart)}, lanes=lanes).run(progress=False)
        recs = [json.loads(line) for f in sorted(out.glob("traces-*.jsonl")) for line in open(f)]
        return results["summary"], sorted(recs, key=lambda r: r["episode_id"])

    one = records(1)
    assert len(one[1]) == 5 and all(r["decisions"] for r in one[1])
    assert records(2) == one
    assert records(3) == one  # unequal lanes: the last has an idle row


def test_refilling_finished_slots_compiles_nothing_per_round(tmp_path, caplog, monkeypatch):
    """Episodes beyond the batch refill the slots of finished ones with fixed shapes: a run compiles each of
    its functions once, however many episodes finish together (slicing that many rows compiled anew for
    every new count, tens of times in a long collection). New episodes are reset in chunks (resetting a
    whole lane for a few of them cost more than a round): with chunks of 2, the episodes are the same."""
    import jax

    import agents.rounds as rounds_module

    cfg = config(tmp_path, "react", episodes=12, batch_size=5)  # a batch size no other test compiles
    with caplog.at_level("WARNING"), jax.log_compiles(True):
        results = Harness(cfg, {"m": ScriptedBackend(smart)}).run(progress=False)
    assert sum(results["statuses"].values()) == 12
    compiled = re.findall(r"Compiling (\S+) with global shapes", caplog.text)
    assert "jit(refill)" in compiled and len(compiled) == len(set(compiled)), compiled
    monkeypatch.setattr(rounds_module, "REFILL_CHUNK", 2)
    chunked = Harness({**cfg, "output": str(tmp_path / "chunked")}, {"m": ScriptedBackend(smart)}).run(progress=False)
    key = lambda r: sorted((e["episode_id"], e["status"], e["delivered"], e["frames"], e["decisions"])  # noqa: E731
                           for e in r["episodes"])
    assert key(chunked) == key(results)


def test_traces_read_back_as_records_and_schema_1_is_refused(tmp_path):
    """One reader: what the writer wrote reads back field for field; an old trace gets a clear error."""
    cfg = config(tmp_path, "coela", episodes=2)
    Harness(cfg, {"m": ScriptedBackend(smart)}).run(progress=False)
    raw = [json.loads(line) for f in sorted((tmp_path / "coela").glob("traces-*.jsonl")) for line in open(f)]
    recs = load_records(str(tmp_path / "coela"))
    assert [r.to_json() for r in recs] == sorted(raw, key=lambda r: r["episode_id"])
    old = tmp_path / "old"
    old.mkdir()
    (old / "traces-00000.jsonl").write_text(json.dumps({**raw[0], "schema": 1}) + "\n")
    with pytest.raises(ValueError, match="trace schema 1, this version reads schema 2 only"):
        load_records(str(old))


def test_coela_messages_reach_the_partner_and_are_traced_as_received(tmp_path):
    cfg = config(tmp_path, "coela", episodes=1)
    cfg["agents"] = [{"planner": "coela", "backend": "m"}]
    Harness(cfg, {"m": ScriptedBackend(smart)}).run(progress=False)
    rec = load_records(str(tmp_path / "coela"))[0]
    sent = [(d.agent, d.choice.text[len("send a message: "):]) for d in rec.decisions
            if d.command.skill == "send_message"]
    heard = [(d.agent, m) for d in rec.decisions for m in d.received]
    assert sent and heard
    assert all(m.sender != agent for agent, m in heard)
    assert {m.text for _, m in heard} <= {text for _, text in sent}
    # Each message is traced once per listener.
    assert len(heard) == len({(agent, m.sender, m.frame, m.text) for agent, m in heard})


def test_split_thought_is_linear_and_splits_at_line_starts():
    import time

    from agents.planners import split_thought

    assert split_thought("Thought: go east.\n\n  action : B") == ("go east.", "B")
    assert split_thought("Thought:\nAction: B") == ("", "B")  # was ("Action: B", "B")
    assert split_thought("I pick B") == ("", "I pick B")
    assert split_thought(None) == ("", "")
    assert split_thought("Plan first.\nACTION:\tgo to <Kitchen> (2000)\n") == ("Plan first.", "go to <Kitchen> (2000)")
    assert split_thought("Action: B\nThought: because") == ("because", "B\nThought: because")
    assert split_thought("Thought: x Action: B") == ("", "Thought: x Action: B")
    start = time.perf_counter()
    for answer in ("\n" * 200_000, "Thought:" + "\n" * 200_000, "\naction" + "\n" * 200_000,
                   "thought:" + "\n" * 200_000 + "x", " \n" * 100_000, "\n action \n" * 20_000):
        split_thought(answer)
    assert time.perf_counter() - start < 5.0  # quadratic regexes took ~8-10 s on 40,000 newlines alone


def test_a_population_seat_plays_as_the_rollout_and_traces_its_habits(tmp_path):
    """A population seat in the harness plays exactly as jaxworld.rollout does (messages included), and
    each episode's record names the habits its agents drew."""
    from jaxworld import episodes, rollout
    from jaxworld import types as T
    from jaxworld.policies.population import Population

    options = {"prevalence": {"chatter": 1.0, "divide_rooms": 1.0, "no_containers": 0.5}, "seed": 3}
    cfg = {"name": "pop", "split": "tdw24-test", "episodes": 4, "batch_size": 4, "world": WORLD,
           "agents": [{"planner": "population", "options": options}], "output": str(tmp_path / "pop")}
    results = Harness(cfg, {}).run(progress=False)
    pop = Population.of(seed=3, **options["prevalence"])
    ids = episodes.split_ids("tdw24-test", 4)
    ref = rollout.run(ids, (pop,), T.Params(**WORLD), batch_size=4)
    got = {e["episode_id"]: e for e in results["episodes"]}
    for i, eid in enumerate(ids):
        assert got[eid]["delivered"] == ref["delivered"][i] and got[eid]["frames"] == ref["frames"][i]
        assert got[eid]["messages"] == ref["messages"][i] > 0
    recs = load_records(str(tmp_path / "pop"))
    drawn = pop.draw(episodes.specs([r.episode_id for r in recs]), T.Params(**WORLD))
    for rec, flags in zip(recs, drawn):
        assert rec.habits and all({"chatter", "divide_rooms"} <= set(h) for h in rec.habits)
        assert [("no_containers" in h) for h in rec.habits] == flags[:, 0].tolist()
        said = [d.choice.text for d in rec.decisions if d.command.skill == "send_message"]
        assert said[0].startswith("send a message: Let us divide the rooms")
        assert any(m.text.startswith("Let us divide") for d in rec.decisions for m in d.received)
    with pytest.raises(ValueError, match="population: unknown habit 'chater'"):
        Harness({**cfg, "agents": [{"planner": "population", "options": {"prevalence": {"chater": 1}}}]}, {})


def test_a_jax_seats_traced_prompt_is_the_prompt_a_talking_llm_seat_sees(tmp_path):
    """Behaviour cloning trains on the JAX seats' traced prompts and evaluates on an LLM seat's: in the same
    state the two are the same text, the menu's message line included (a cloned model otherwise meets a
    line at evaluation that no training prompt had)."""
    jax_cfg = {"name": "jax", "split": "tdw24-test", "episodes": 2, "batch_size": 2, "style": "compact",
               "agents": [{"planner": "heuristic"}, {"planner": "heuristic"}], "world": WORLD,
               "trace_jax_prompts": True, "output": str(tmp_path / "jax")}
    Harness(jax_cfg, {}).run(progress=False)
    llm_cfg = config(tmp_path, "react", episodes=2, trace_prompts=True,
                     agents=[{"planner": "react", "backend": "m", "options": {"messages": ["On my way."]}},
                             {"planner": "heuristic"}])
    Harness(llm_cfg, {"m": ScriptedBackend(smart)}).run(progress=False)
    first = {}
    for name in ("jax", "react"):
        for rec in load_records(str(tmp_path / name)):
            first[name, rec.episode_id] = next(d.prompt for d in rec.decisions if d.agent == 0)
    for eid in {e for _, e in first}:
        assert first["jax", eid] == first["react", eid]
        assert re.search(r"^[A-Z]+\. send a message: <your message>$", first["jax", eid], re.M)
    # A message a JAX seat sent is answered as written, off the menu's open line (what cloning trains on).
    from llawco.stages import answer_of
    pop_cfg = {**jax_cfg, "agents": [{"planner": "population", "options": {"prevalence": {"chatter": 1.0}}},
                                     {"planner": "heuristic"}], "output": str(tmp_path / "pop")}
    Harness(pop_cfg, {}).run(progress=False)
    sent = [d for rec in load_records(str(tmp_path / "pop")) for d in rec.decisions
            if d.agent == 0 and d.command.skill == "send_message"]
    assert sent and all(answer_of(d, "texts") == d.choice.text and d.choice.letter is None
                        and d.choice.text.startswith("send a message: ") and "<your message>" not in d.choice.text
                        for d in sent)
