"""The law study's pieces: the rules analyst that separates causes, short law-citing thoughts, and the
idealised-imitation ceiling (habit mixes played in JAX)."""

import json
import os
import re

import numpy as np
import pytest
import yaml

from jaxworld import episodes, rollout
from jaxworld import types as T
from jaxworld.policies.population import HABITS, Population
from jaxworld.trace import Choice, Command, DecisionRecord, EpisodeRecord, Message, load_records
from llawco import stages
from llawco.analysts import LLMAnalyst, RulesAnalyst, cite, detect_patterns, make_analyst, relevant_law, state_fact
from llawco.inference import LLawCoPlanner
from llawco.laws import Law, cited_law, load_laws, save_laws
from llawco.traces import episode_text

TINY = T.Params(max_frames=600, move_frames=6)


def _d(agent, index, skill, arg0=0, result="success", frame=None, carrying=0, room=0, thought="", received=()):
    text = {"explore": "explore current room <Kitchen> (1000)", "go_to": f"go to <Room> ({arg0}000)",
            "grasp_target": f"go grasp target object <apple> ({arg0})",
            "grasp_container": f"go grasp container <bowl> ({arg0})",
            "transport": "transport objects I'm holding to the bed",
            "send_message": "send a message: hi", "wait": "wait"}[skill]
    return DecisionRecord(agent, index, index * 50 if frame is None else frame, "population",
                          Choice("A", text, Command(skill, arg0)), thought=thought, received=received,
                          result=result, truth={"room": room, "carrying": carrying, "delivered": 0, "explored": 0})


def _record(eid, rate, alice, bob=(), habits=None):
    decisions = [*alice, *bob]
    return EpisodeRecord(eid, "h", T.WORLD_VERSION, {"max_frames": 3000}, ["population", "heuristic"], "completed",
                         {"transport_rate": rate, "delivered": int(rate * 10), "frames": 3000}, decisions,
                         habits=habits)


def _alice(explores=1, messages=0, container=True):
    out = [_d(0, 0, "grasp_container" if container else "grasp_target", 5)]
    out += [_d(0, 1 + i, "explore", room=3) for i in range(explores)]
    out += [_d(0, 10 + i, "send_message") for i in range(messages)]
    return out


def test_patterns_are_the_reflected_agents_own():
    # Bob re-explores a room five times and chatters; Alice does neither.
    bob = [_d(1, i, "explore", room=2) for i in range(5)] + [_d(1, 9 + i, "send_message") for i in range(4)]
    rec = _record("e", 0.5, _alice(), bob)
    assert detect_patterns(rec, (1,))["re_explore"] == 4 and detect_patterns(rec, (1,))["chatter"] == 3
    alice = detect_patterns(rec, (0,))
    assert alice["re_explore"] == 0 and alice["chatter"] == 0


def test_full_hands_are_a_full_load_under_full_load_2():
    # Two hands full is a full load by Carry Full Loads' own words; one target is a small trip either way;
    # a trip in the last fifth of the budget (frame 2400 of 3000) is never one. Under the study's rule a busy
    # two-handed team out-counts one that goes with a single target, so the single trips do not stand out.
    trips = [_d(0, 1, "transport", carrying=2), _d(0, 2, "transport", carrying=2), _d(0, 3, "transport", carrying=1),
             _d(0, 4, "transport", carrying=4), _d(0, 5, "transport", carrying=1, frame=2400)]
    rec = _record("e", 0.5, [_d(0, 0, "grasp_target", 5), *trips])
    assert detect_patterns(rec, (0,))["small_trips"] == 3  # the study's rule: under 4 targets
    assert detect_patterns(rec, (0,), full_load=2)["small_trips"] == 1
    two_handed = [_record(f"t{i}", 0.9, [_d(0, 0, "grasp_target", 5)] + [_d(0, 1 + j, "transport", carrying=2)
                                                                          for j in range(6)]) for i in range(4)]
    single = [_record(f"s{i}", 0.3, [_d(0, 0, "grasp_target", 5)] + [_d(0, 1 + j, "transport", carrying=1)
                                                                      for j in range(5)]) for i in range(2)]
    for full_load, singles_stand_out in ((4, False), (2, True)):
        analyst = RulesAnalyst(agents=(0,), full_load=full_load)
        analyst.fit(two_handed + single, tau=0.6)
        assert ("less than a full load" in (analyst.failure_reason(single[0]) or "")) == singles_stand_out
    for bad in (3, 0, "2"):
        with pytest.raises(ValueError, match="analyst option full_load must be one of 2, 4, got"):
            make_analyst("rules", full_load=bad)


def test_a_reason_names_every_pattern_above_its_median_and_none_without_one():
    plain = [_record(f"p{i}", 0.9, _alice()) for i in range(6)]
    bad = _record("bad", 0.3, _alice(explores=4, messages=3, container=False)
                  + [_d(0, 20, "transport", carrying=1), _d(0, 21, "wait"), _d(0, 22, "go_to", 3)])
    quiet = _record("quiet", 0.3, _alice())  # failed, but with nothing above the medians
    analyst = RulesAnalyst(agents=(0,))
    stats = analyst.fit(plain + [bad, quiet], tau=0.8)
    assert stats.median["re_explore"] == 0.0 and stats.failed_episodes == 2
    reason = analyst.failure_reason(bad)
    for words in ("already explored (3 times)", "changed nothing (2 of them)", "never used a container",
                  "less than a full load (1 trips)", "waited (1 times)", "fully seen (1 times)"):
        assert words in reason  # more than three causes: no top-3 cut
    assert reason.startswith("The episode failed because Alice ")
    assert analyst.failure_reason(quiet) is None


def test_laws_rank_by_count_or_lift_and_keep_their_evidence(tmp_path):
    # re_explore shows in 3 failures and 3 successes; no_container in 2 failures and no success.
    recs = [_record(f"s{i}", 0.9, _alice(explores=3 if i < 3 else 1)) for i in range(8)]
    recs += [_record(f"f{i}", 0.2, _alice(explores=3)) for i in range(3)]
    recs += [_record(f"g{i}", 0.2, _alice(container=False)) for i in range(2)]
    reasons = []
    for rank in ("count", "lift"):
        analyst = RulesAnalyst(agents=(0,), rank=rank)
        analyst.fit(recs, tau=0.8)
        reasons = [(r.episode_id, analyst.failure_reason(r)) for r in recs if r.metrics["transport_rate"] < 0.8]
        laws = analyst.summarize(reasons, k=1)
        assert [l.name for l in laws] == (["Remember Explored Rooms"] if rank == "count" else ["Prioritize Containers"])
    laws = analyst.summarize(reasons, k=5)
    save_laws(str(tmp_path / "laws.yaml"), laws)
    back = {l.name: l for l in load_laws(str(tmp_path / "laws.yaml"))}
    assert back["Prioritize Containers"].evidence == {"failed": 2, "successful": 0, "failed_episodes": 5,
                                                      "successful_episodes": 8, "lift": pytest.approx(4.2857, abs=1e-4)}
    assert back["Prioritize Containers"].provenance == ("g0", "g1")
    with pytest.raises(ValueError, match="rank must be one of count, lift"):
        RulesAnalyst(rank="median")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['max_break_rate'\]; allowed: agents, full_load, max_breaks"):
        make_analyst("rules", max_break_rate=0.3)


def test_alignment_counts_the_reflected_agents_breaks_only():
    laws = [Law("Remember Explored Rooms", "Do not explore a room twice.")]
    bob_bad = [_d(1, i, "explore", room=2) for i in range(5)]
    recs = [_record(f"p{i}", 0.9, _alice()) for i in range(5)]
    both = _record("bob", 0.9, _alice(), bob_bad)
    alice_bad = _record("alice", 0.9, _alice(explores=4))
    analyst = RulesAnalyst(agents=(0,))
    analyst.fit(recs + [both, alice_bad], tau=0.8)
    assert analyst.aligned(both, laws)[0]
    ok, why = analyst.aligned(alice_bad, laws)
    assert not ok and why == "Breaks Remember Explored Rooms (3x)."
    tolerant = RulesAnalyst(agents=(0,), max_breaks=1)
    tolerant.fit(recs + [both, alice_bad], tau=0.8)
    assert tolerant.aligned(alice_bad, laws)[0]


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OBS = ("goal: Transport 2 apples to the bed. bed: <Bedroom> (4000)\n"
       "me: Alice | frame 1086/3000 | delivered 2/10\nhold: <apple> (944) | -\nhere: <Bedroom> (4000) part: -\n"
       "rooms: <Kitchen> (1000) all: <bowl> (545); <Bathroom> (2000) none: -; <Office> (5000) part: -\n")


def test_short_thoughts_cite_a_law_and_a_fact_from_the_observation():
    laws = [Law("Prioritize Containers", "Fetch a container."), Law("Divide the Rooms", "Split the rooms.")]
    analyst = RulesAnalyst()
    assert analyst.reflect("", OBS, "go grasp container <bowl> (545)", laws) == \
        "Prioritize Containers | holding 1 target"
    assert analyst.reflect("", OBS, "explore current room <Office> (5000)", laws) == \
        "Divide the Rooms | 2 rooms left to explore"
    # No law of the set bears on a transport: the thought cites none.
    assert relevant_law("transport objects I'm holding to the bed", laws) is None
    assert "Prioritize" not in analyst.reflect("", OBS, "transport objects I'm holding to the bed", laws)
    # Regression: with no law for transports, every transport was dropped from the SFT data, and the
    # tuned model never went to the bed. The law that bears on every action takes such steps.
    general = laws + [Law("Check Before Acting", "Only choose actions that can start now.")]
    assert relevant_law("transport objects I'm holding to the bed", general).name == "Check Before Acting"
    assert relevant_law("go grasp container <bowl> (545)", general).name == "Prioritize Containers"
    # Facts are copied or compared, never computed: the hands for what can start now, the time phase.
    assert state_fact(OBS, "invalid") == "holding 1 target"
    assert state_fact(OBS, "chatter") == "2 rooms left to explore"
    assert state_fact(OBS, "left_in_hand") == "time enough"
    assert state_fact(OBS.replace("frame 1086/3000", "frame 2400/3000"), "left_in_hand") == "time is short"
    assert state_fact(OBS.replace("frame 1086/3000", "frame 2399/3000"), None) == "time enough"
    assert state_fact("nothing to read", "small_trips") == "no state fact"


def test_room_fact_here_makes_the_exploring_thought_decide_between_exploring_and_leaving():
    """`room_fact: here`: the exploring laws state whether the room the agent is in is fully seen, and
    bear on leaving a fully seen room too, so the same law precedes an explore (room not fully seen) and a
    go (room fully seen). With `left` every thought citing Remember Explored Rooms preceded an explore,
    and the tuned model learned 'this law, then explore' and explored fully seen rooms again."""
    laws = [Law("Remember Explored Rooms", "Do not explore a room you have already explored."),
            Law("Go Where the Work Is", "Do not walk into rooms you have fully seen.")]
    here = RulesAnalyst(room_fact="here")
    seen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) all:")
    assert here.reflect("", OBS, "explore current room <Bedroom> (4000)", laws) == \
        "Remember Explored Rooms | here part"
    assert here.reflect("", seen, "go to <Office> (5000)", laws) == "Remember Explored Rooms | here all"
    assert here.reflect("", OBS, "go to <Office> (5000)", laws) == "Go Where the Work Is | 2 rooms left to explore"
    unseen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) none:")
    assert state_fact(unseen, "re_explore", "here") == "here none"
    # The default keeps the committed study's thoughts.
    assert RulesAnalyst().reflect("", seen, "go to <Office> (5000)", laws) == "Go Where the Work Is | 2 rooms left to explore"
    assert RulesAnalyst().reflect("", OBS, "explore current room <Bedroom> (4000)", laws) == \
        "Remember Explored Rooms | 2 rooms left to explore"
    with pytest.raises(ValueError, match="analyst option room_fact must be one of left, here, status, got 'there'"):
        RulesAnalyst(room_fact="there")
    with pytest.raises(ValueError, match="room_fact must be one of left, here, status, got 'there'"):
        state_fact(OBS, "re_explore", "there")


def test_room_fact_status_states_the_room_in_the_explore_options_words(explore_status_traces):
    """`room_fact: status`: the exploring laws' thoughts state the room the agent is in as the explore option
    of a menu with the explore option's status ends (`fully explored`), words that occur once in such a
    prompt; the laws bear on the same steps as under `here`. With `here`, the tuned model wrote "here part"
    before explores of fully seen rooms: the `here:` word is one of a line of status words."""
    laws = [Law("Remember Explored Rooms", "Do not explore a room you have already explored."),
            Law("Go Where the Work Is", "Do not walk into rooms you have fully seen.")]
    status, here = RulesAnalyst(room_fact="status"), RulesAnalyst(room_fact="here")
    seen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) all:")
    unseen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) none:")
    assert status.reflect("", OBS, "explore current room <Bedroom> (4000)", laws) == \
        "Remember Explored Rooms | partly explored"
    assert status.reflect("", seen, "go to <Office> (5000)", laws) == "Remember Explored Rooms | fully explored"
    assert state_fact(unseen, "re_explore", "status") == "not explored"
    for obs, action in ((OBS, "explore current room <Bedroom> (4000)"), (seen, "go to <Office> (5000)"),
                        (OBS, "go to <Office> (5000)"), (seen, "transport objects I'm holding to the bed")):
        assert status.law_for(action, obs, laws) == here.law_for(action, obs, laws)
    assert status.reflect("", OBS, "go to <Office> (5000)", laws) == "Go Where the Work Is | 2 rooms left to explore"
    # On real prompts with the explore option's status, the fact is the explore option's own ending.
    facts = set()
    for rec in load_records(explore_status_traces["output"]):
        for d in rec.decisions:
            fact = state_fact(d.prompt, "re_explore", "status")
            assert re.search(rf"^[A-Z]+\. explore current room <\w+> \(\d+\), {fact}$", d.prompt, re.M)
            facts.add(fact)
    assert {"partly explored", "fully explored"} <= facts
    planner = LLawCoPlanner(law_set=laws, constrained=True, room_fact="status")
    assert planner.observed_thoughts(seen) == ("Remember Explored Rooms | fully explored",
                                               "Go Where the Work Is | 2 rooms left to explore")


def test_fact_first_thoughts_copy_the_fact_before_the_law_is_chosen():
    """`thoughts: fact_first` writes `<state fact> | <law>`: the model copies the fact from the observation
    first, and chooses the law (and the action after it) given it. With the law first, the law chosen from
    the state's look decided the action, and the fact written after it was ignored (docs/cpu_study)."""
    laws = [Law("Remember Explored Rooms", "Do not explore a room you have already explored."),
            Law("Go Where the Work Is", "Do not walk into rooms you have fully seen.")]
    seen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) all:")
    first = RulesAnalyst(room_fact="here", thoughts="fact_first")
    assert first.reflect("", seen, "go to <Office> (5000)", laws) == "here all | Remember Explored Rooms"
    assert first.reflect("", OBS, "explore current room <Bedroom> (4000)", laws) == \
        "here part | Remember Explored Rooms"
    # The same law is cited whichever the order, and a step no law bears on still cites none.
    for thought in (first.reflect("", seen, "go to <Office> (5000)", laws),
                    RulesAnalyst(room_fact="here").reflect("", seen, "go to <Office> (5000)", laws)):
        assert cited_law(thought, laws).name == "Remember Explored Rooms"
    none = RulesAnalyst(thoughts="fact_first").reflect("", OBS, "transport objects I'm holding to the bed", laws)
    assert none == "time enough | No law bears on this" and cited_law(none, laws) is None
    # The planner offers its observed thoughts in the same order.
    planner = LLawCoPlanner(law_set=laws, constrained=True, room_fact="here", thoughts="fact_first")
    assert planner.observed_thoughts(seen) == ("here all | Remember Explored Rooms",
                                               "2 rooms left to explore | Go Where the Work Is")


def test_law_thoughts_name_the_law_alone():
    """`thoughts: law` writes the law's name alone: nothing is copied from the prompt, the thought is the
    choice of law (the one the short form cites), and the action after it reads the state from the prompt.
    A step no law bears on still cites none; the planner offers the names in its laws' order."""
    laws = [Law("Remember Explored Rooms", "Do not explore a room you have already explored."),
            Law("Go Where the Work Is", "Do not walk into rooms you have fully seen.")]
    seen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) all:")
    named, short = RulesAnalyst(room_fact="status", thoughts="law"), RulesAnalyst(room_fact="status")
    steps = [(seen, "go to <Office> (5000)"), (OBS, "explore current room <Bedroom> (4000)"),
             (OBS, "transport objects I'm holding to the bed")]
    for observation, action in steps:
        thought, full = named.reflect("", observation, action, laws), short.reflect("", observation, action, laws)
        assert " | " not in thought and full.split(" | ")[0] == thought
        assert cited_law(thought, laws) is cited_law(full, laws)
    assert named.reflect("", OBS, "transport objects I'm holding to the bed", laws) == "No law bears on this"
    assert cite(laws[1], seen, "status", "law") == "Go Where the Work Is"
    planner = LLawCoPlanner(law_set=laws, constrained=True, room_fact="status", thoughts="law")
    assert planner.observed_thoughts(seen) == ("Remember Explored Rooms", "Go Where the Work Is")


def test_reflect_drops_and_counts_steps_that_fit_no_law(tmp_path):
    alice = [_d(0, 0, "grasp_container", 5), _d(0, 1, "transport", carrying=4)]
    for d in alice:
        d.prompt = OBS + "options:\nA. x"
    rec = _record(episodes.split_ids("train", 1)[0], 0.9, alice)
    traces = tmp_path / "traces"
    traces.mkdir()
    (traces / "traces-00000.jsonl").write_text(json.dumps(rec.to_json()) + "\n")
    save_laws(str(tmp_path / "laws.yaml"), [Law("Prioritize Containers", "Fetch a container.")])
    stages._write_jsonl(str(tmp_path / "kept.jsonl"), [{"episode_id": rec.episode_id, "aligned": True}])
    counts = stages.reflect(str(traces), str(tmp_path / "laws.yaml"), str(tmp_path / "kept.jsonl"),
                            str(tmp_path / "sft.jsonl"), RulesAnalyst(), answers="texts")
    assert counts["examples"] == 1 and counts["dropped"] == 1 and counts["regenerated"] == 1
    row = stages.read_jsonl(str(tmp_path / "sft.jsonl"))[0]
    assert row["messages"][2]["content"] == \
        "Thought: Prioritize Containers | holding 1 target\nAction: go grasp container <bowl> (5)"


def test_the_llm_analyst_sees_thoughts_messages_and_the_original_thought():
    from agents.llm.scripted import ScriptedBackend

    heard = Message(1, 40, "I take the kitchen")
    rec = _record("e", 0.5, [_d(0, 0, "explore", thought="Divide the Rooms: the office is mine", received=(heard,))])
    text = episode_text(rec)
    assert "heard Bob: I take the kitchen" in text and "thought: Divide the Rooms: the office is mine" in text
    prompts = []
    analyst = LLMAnalyst(ScriptedBackend(lambda r: prompts.append(r.messages[-1][1]) or "Divide the Rooms."))
    analyst.reflect("(none)", OBS, "explore current room", [Law("Divide the Rooms", "Split.")],
                    thought="the office is mine")
    assert "What I thought then: the office is mine" in prompts[0]


def test_mix_sweep_plays_each_mix_as_its_own_population():
    ids = episodes.split_ids("test", 6)
    pop = Population(seed=3)
    mixes = [{}, {"no_containers": 1.0, "epsilon": 0.5}, {"small_trips": 0.6, "chatter": 0.6}]
    swept = rollout.mix_sweep(ids, (pop, "heuristic"), pop, mixes, TINY, batch_size=6)
    for i, mix in enumerate(mixes):
        alone = rollout.run(ids, (Population.of(seed=3, **mix), "heuristic"), TINY, shard=False)
        np.testing.assert_array_equal(swept["delivered"][i], alone["delivered"])
    with pytest.raises(ValueError, match="unknown habit 'naps'"):
        rollout.mix_sweep(ids, (pop, "heuristic"), pop, [{"naps": 0.5}], TINY)
    with pytest.raises(ValueError, match="must be one of the team"):
        rollout.mix_sweep(ids, ("heuristic",), pop, mixes, TINY)


def test_ceiling_rows_from_the_population_traces(tmp_path):
    from llawco import ceiling
    from llawco.pipeline import load_pipeline_config

    world = {"max_frames": 600, "move_frames": 6}
    collect = {"name": "c", "split": "train", "episodes": 12, "batch_size": 12, "style": "compact",
               "agents": [{"planner": "population", "options": {"seed": 1, "prevalence": {h: 0.4 for h in HABITS}}},
                          {"planner": "heuristic"}], "trace_jax_prompts": True, "world": world}
    evaluate = {"name": "e", "split": "test", "episodes": 8, "batch_size": 8, "style": "compact",
                "agents": [{"planner": "llawco", "backend": "m"}, {"planner": "heuristic"}],
                "backends": {"m": {"type": "scripted"}}, "world": world}
    for name, data in (("collect.yaml", collect), ("eval.yaml", evaluate)):
        (tmp_path / name).write_text(yaml.safe_dump(data))
    pipe = {"name": "t", "run_dir": str(tmp_path / "run"), "collect": {"config": str(tmp_path / "collect.yaml")},
            "tau": 0.5, "k": 2, "reflect_agents": [0], "analyst": {"kind": "rules"},
            "sft": {"model": "unused", "max_steps": 1}, "eval": {"config": str(tmp_path / "eval.yaml")},
            "ablate": {"variants": ["full", "no_sft", "no_laws", "no_filter"], "k": [1, 2]}}
    (tmp_path / "pipe.yaml").write_text(yaml.safe_dump(pipe))
    cfg = load_pipeline_config(str(tmp_path / "pipe.yaml"))
    result = ceiling.ceiling(cfg, progress=False)
    rows = result["rows"]
    assert list(rows) == ["population", "base", "full", "no_sft", "no_laws", "no_filter", "k1", "k2"]
    assert rows["population"]["mix"] == {h: 0.4 for h in HABITS}
    assert rows["no_filter"]["mix"] == rows["base"]["mix"] == rows["no_sft"]["mix"]
    assert rows["base"]["kept"] == 12 and rows["full"]["kept"] <= rows["no_laws"]["kept"] <= 12
    assert rows["full"]["vs_full"] is None and rows["k2"]["vs_full"]["diff"] == 0.0  # K = 2 is Full
    assert all(r["transport_rate"]["n"] == 8 for r in rows.values())
    js, md = ceiling.write(result, str(tmp_path))
    assert json.loads(open(js).read())["rows"]["full"]["kept"] == rows["full"]["kept"]
    assert "| LLawCo (Full) (`full`) |" in open(md).read()


def test_the_law_planner_talks_with_its_fixed_messages(tmp_path):
    """Regression: a constrained law planner could not talk (Talk was always 0): its fixed messages are
    allowed answers beside the menu's, and a chosen one is sent and counted."""
    from agents.harness import Harness
    from agents.llm.scripted import ScriptedBackend
    from jaxworld.trace import load_records
    from llawco.inference import LLawCoPlanner

    said = "Let us divide the rooms: I explore mine, you explore yours."
    planner = LLawCoPlanner(law_set=[Law("Divide the Rooms", "Split the rooms.")], constrained=True,
                            answers="texts", messages=[said])
    assert planner.menu_has_message()
    seen = []

    def fn(request):
        seen.append(request.allowed)
        return f"send a message: {said}" if len(seen) == 1 else request.allowed[0]

    cfg = {"name": "talk", "split": "test", "episodes": 1, "batch_size": 1, "style": "compact",
           "agents": [{"planner": "llawco", "backend": "m",
                       "options": {"constrained": True, "answers": "texts", "messages": [said],
                                   "laws": str(tmp_path / "laws.yaml")}},
                      {"planner": "heuristic"}],
           "backends": {"m": {"type": "scripted"}}, "world": {"max_frames": 300, "move_frames": 6},
           "output": str(tmp_path / "out")}
    save_laws(str(tmp_path / "laws.yaml"), [Law("Divide the Rooms", "Split the rooms.")])
    results = Harness(cfg, {"m": ScriptedBackend(fn)}).run(progress=False)
    assert f"send a message: {said}" in seen[0]
    assert results["episodes"][0]["messages"] >= 1
    first = load_records(str(tmp_path / "out"))[0].of(0)[0]
    assert first.command.skill == "send_message" and first.command.text == said
    with pytest.raises(ValueError, match="each message must be a non-empty text"):
        LLawCoPlanner(law_set=[Law("A", "b")], messages=["  "])


def test_every_rules_config_builds_its_analyst():
    """Regression: configs kept `max_break_rate` after the rules analyst dropped it, and failed only
    when a run reached its analyst."""
    import pathlib

    from llawco import pipeline

    configs = sorted((pathlib.Path(__file__).parents[1] / "configs" / "llawco").glob("*.yaml"))
    built = 0
    for path in configs:
        cfg = pipeline.load_pipeline_config(str(path))
        if cfg["analyst"]["kind"] == "rules":
            assert isinstance(pipeline._analyst(cfg), RulesAnalyst), path.name
            built += 1
    assert built >= 3


def test_the_intervention_answers_are_scored_among_the_menu_and_the_messages():
    """Regression: the intervention's planners dropped the seat's fixed messages, so a menu with an open
    message was answered in free text, and all 100 sampled answers of the study failed to parse."""
    from agents.llm.scripted import ScriptedBackend
    from llawco import ablate, studies
    from llawco.inference import LLawCoPlanner

    menu = studies.options_from_lines(["A. go to <Kitchen> (1000)", "B. send a message: <your message>"])
    seat = {"answers": "texts", "constrained": True, "messages": ["I take the kitchen."], "max_tokens": 5}
    options = ablate.intervention_options(seat)
    assert options == {"answers": "texts", "constrained": True, "messages": ["I take the kitchen."]}
    laws = [Law("Divide the Rooms", "Split the rooms.")]
    planner = LLawCoPlanner(law_set=laws, **options)
    seen = []
    backend = ScriptedBackend(lambda r: seen.append(r.allowed) or r.allowed[-1])  # answers among the allowed
    result = studies.intervention(backend, laws, OBS, menu, 4, planner=planner)
    assert seen[0] == ("go to <Kitchen> (1000)", "send a message: I take the kitchen.")
    assert result.actions == {"send a message: <your message>": 4}


def test_observed_thought_decoding_offers_every_prompt_law_with_the_fact_its_observation_shows(tmp_path):
    """`thought_decoding: observed`: a small model wrote "here part" in rooms its prompt showed fully seen
    and explored them again. The thought is then chosen with the action among allowed answers, each law of
    the prompt cited with the fact the observation shows (as reflection writes it), so a cited fact is true."""
    from agents.harness import Harness
    from agents.llm.scripted import ScriptedBackend
    from agents.planners import split_thought
    from jaxworld.trace import load_records
    from llawco.analysts import cite
    from llawco.inference import LLawCoPlanner
    from llawco import pipeline

    laws = [Law("Remember Explored Rooms", "Do not explore a room you have already explored."),
            Law("Prioritize Containers", "Fetch a container early.")]
    save_laws(str(tmp_path / "laws.yaml"), laws)
    requests = []

    def fn(request):
        requests.append(request)
        return request.allowed[-1]  # the last law, with the menu's last option

    options = {"constrained": True, "answers": "texts", "laws": str(tmp_path / "laws.yaml"),
               "thought_decoding": "observed", "room_fact": "here"}
    cfg = {"name": "observed", "split": "test", "episodes": 1, "batch_size": 1, "style": "compact",
           "agents": [{"planner": "llawco", "backend": "m", "options": options}, {"planner": "heuristic"}],
           "backends": {"m": {"type": "scripted"}}, "world": {"max_frames": 300, "move_frames": 6},
           "trace_prompts": True, "output": str(tmp_path / "out")}
    Harness(cfg, {"m": ScriptedBackend(fn)}).run(progress=False)
    decisions = load_records(str(tmp_path / "out"))[0].of(0)
    assert len(requests) == len(decisions) >= 2
    for request, d in zip(requests, decisions):
        assert request.answer_after is None  # thought and action are one allowed answer
        thoughts = [cite(law, d.prompt, "here") for law in laws]
        actions = sorted({split_thought(a)[1] for a in request.allowed})
        assert sorted(request.allowed) == sorted(f"Thought: {t}\nAction: {a}" for t in thoughts for a in actions)
        assert d.thought == thoughts[-1] and d.choice.text == split_thought(request.allowed[-1])[1]
    assert thoughts[0].startswith("Remember Explored Rooms | here ")
    with pytest.raises(ValueError, match="thought_decoding: observed .* needs constrained: true"):
        LLawCoPlanner(law_set=laws, thought_decoding="observed")
    with pytest.raises(ValueError, match="thought_decoding must be one of free, observed, got 'guess'"):
        LLawCoPlanner(law_set=laws, constrained=True, thought_decoding="guess")
    with pytest.raises(ValueError, match="planner llawco option room_fact must be one of left, here, status, got 'there'"):
        LLawCoPlanner(law_set=laws, constrained=True, room_fact="there")
    with pytest.raises(ValueError, match="planner llawco option thoughts must be one of full, short, fact_first, law, got 'long'"):
        LLawCoPlanner(law_set=laws, constrained=True, thoughts="long")
    with pytest.raises(ValueError, match="analyst option thoughts must be one of full, short, fact_first, law, got 'long'"):
        RulesAnalyst(thoughts="long")
    # The pipeline gives the planner the analyst's fact rule, so that the offered thoughts are reflection's.
    study = pipeline.load_pipeline_config(os.path.join(ROOT, "configs", "llawco", "cpu_study.yaml"), ["analyst.room_fact=here", "eval.overrides=[agents.0.options.thought_decoding=observed]"])
    seat = pipeline.eval_config(study, None, None)["agents"][0]
    assert seat["options"]["room_fact"] == "here" and seat["options"]["thoughts"] == "short"
    # The rows without thought play ReAct (or the planners table's RoCo, ...) seats, which take none of
    # the law planner's options: the same eval overrides must still make a planner for them.
    from agents.planners import make_planner
    from llawco.ablate import variant_configs
    rows = variant_configs({**study, "ablate": {**study["ablate"], "planners": ["roco", "coela"]}})
    for key in ("no_laws", "no_thought", "base", "planner_roco", "planner_coela"):
        seat = pipeline.eval_config(rows[key][1], None, None)["agents"][0]
        assert seat["planner"] != "llawco" and not set(seat["options"]) & set(pipeline.LAW_PLANNER_OPTIONS), key
        make_planner(seat["planner"], **seat["options"])


def test_state_laws_name_the_action_a_state_calls_for():
    """`state_laws: true`: a pattern whose right action turns on a state leads to one law per state, so that
    the law a thought names is the choice. With one Remember Explored Rooms before explores of partly seen
    rooms and leaving fully seen ones, a 4-layer model wrote the law with the true fact and explored fully
    seen rooms again (docs/cpu_study/README.md, twenty-second session)."""
    from llawco.analysts import STATE_LAWS, law_holds, laws_of

    recs = [_record(f"s{i}", 0.9, _alice()) for i in range(4)]
    recs += [_record(f"f{i}", 0.2, _alice(explores=3)) for i in range(3)]
    stated = RulesAnalyst(agents=(0,), room_fact="status", state_laws=True)
    stated.fit(recs, tau=0.8)
    reasons = [(r.episode_id, stated.failure_reason(r)) for r in recs[4:]]
    laws = stated.summarize(reasons, k=1)  # one failure cause, its two state laws
    assert [l.name for l in laws] == ["Leave Explored Rooms", "Explore Unfinished Rooms"]
    assert laws[0].provenance == laws[1].provenance == ("f0", "f1", "f2") and laws[0].evidence == laws[1].evidence
    plain = RulesAnalyst(agents=(0,), room_fact="status")
    plain.fit(recs, tau=0.8)
    assert [l.name for l in plain.summarize(reasons, k=1)] == ["Remember Explored Rooms"]
    # A re-explore breaks the law for fully seen rooms; the filter counts the pattern once either way.
    assert stated.aligned(recs[4], laws) == (False, "Breaks Leave Explored Rooms (2x).")
    assert stated.broken(recs[4], laws[::-1]) == {"Leave Explored Rooms": 2}

    seen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) all:")
    two = OBS.replace("hold: <apple> (944) | -", "hold: <apple> (944) | <apple> (945)")
    pool = [Law(*nd) for p in STATE_LAWS for nd in laws_of(p, state_laws=True)]
    check = Law("Check Before Acting", "Only choose actions that can start now.")
    cases = [(OBS, "explore current room <Bedroom> (4000)", "Explore Unfinished Rooms | partly explored"),
             (seen, "go to <Office> (5000)", "Leave Explored Rooms | fully explored"),
             (two, "transport objects I'm holding to the bed", "Deliver Full Loads | holding 2 targets"),
             # A hand free: fetching another target is what Fill Your Hands First says.
             (OBS, "go grasp target object <apple> (946)", "Fill Your Hands First | holding 1 target"),
             # A step that breaks the state's law (a re-explore, a small trip) does not cite it.
             (seen, "explore current room <Bedroom> (4000)", "Check Before Acting | holding 1 target"),
             (OBS, "transport objects I'm holding to the bed", "Check Before Acting | holding 1 target"),
             (two, "go grasp target object <apple> (946)", "Check Before Acting | holding 2 targets")]
    for obs, action, thought in cases:
        assert stated.reflect("", obs, action, pool + [check]) == thought, (obs, action)
    # Each state law is followed by its one action only.
    assert stated.reflect("", seen, "explore current room <Bedroom> (4000)", pool).startswith("No law bears")
    # Only the law of the state the observation shows bears; without a state law, the rest as before.
    assert [law_holds(l, OBS) for l in pool] == [False, True, True, False]
    assert [law_holds(l, seen) for l in pool] == [True, False, True, False]
    assert not any(law_holds(l, None) for l in pool) and law_holds(check, None)
    assert RulesAnalyst(room_fact="status").reflect("", OBS, "go grasp target object <apple> (946)", [check]) == \
        "Check Before Acting | holding 1 target"
    with pytest.raises(ValueError, match="analyst option state_laws must be true or false, got 'yes'"):
        RulesAnalyst(state_laws="yes")


def test_observed_thought_decoding_offers_the_state_laws_of_the_observed_state_only():
    """With state laws the observed decoding offers the law of the state the observation shows (in a
    fully seen room Leave Explored Rooms, never Explore Unfinished Rooms), so the name chosen is true."""
    from llawco.analysts import laws_of

    pool = [Law(*nd) for nd in laws_of("re_explore", state_laws=True)]
    pool.append(Law("Prioritize Containers", "Fetch a container early."))
    planner = LLawCoPlanner(law_set=pool, constrained=True, thought_decoding="observed", room_fact="status")
    seen = OBS.replace("here: <Bedroom> (4000) part:", "here: <Bedroom> (4000) all:")
    assert planner.observed_thoughts(OBS) == ("Explore Unfinished Rooms | partly explored",
                                              "Prioritize Containers | holding 1 target")
    assert planner.observed_thoughts(seen) == ("Leave Explored Rooms | fully explored",
                                               "Prioritize Containers | holding 1 target")
    # A state law is paired with its own action only, so the thought stays true of the action.
    from jaxworld.text.menu import Option

    menu = [Option("A", "explore current room <Bedroom> (4000), fully explored", None),
            Option("B", "go to <Office> (5000)", None), Option("C", "go grasp container <bowl> (545)", None)]
    texts = tuple(o.text for o in menu)
    answers = planner.observed_answers(seen, menu, texts)
    assert [a for a in answers if "Leave Explored Rooms" in a] == [
        "Thought: Leave Explored Rooms | fully explored\nAction: go to <Office> (5000)"]
    assert len([a for a in answers if "Prioritize Containers" in a]) == 3
    lettered = LLawCoPlanner(law_set=pool, constrained=True, thought_decoding="observed", room_fact="status",
                             answers="letters")
    assert [a for a in lettered.observed_answers(seen, menu, ("A", "B", "C")) if "Leave" in a] == [
        "Thought: Leave Explored Rooms | fully explored\nAction: B"]
    # Without a plain law, a state law whose action is not on the menu still leaves every pair.
    assert len(LLawCoPlanner(law_set=pool[:2], constrained=True, thought_decoding="observed",
                             room_fact="status").observed_answers(seen, menu[2:], texts[2:])) == 1
    # An observation without the state's line offers every law rather than none.
    lone = LLawCoPlanner(law_set=pool[:2], constrained=True, thought_decoding="observed", room_fact="status")
    assert len(lone.observed_thoughts("nothing to read")) == 2
