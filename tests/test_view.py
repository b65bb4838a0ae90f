"""The HTML episode viewer: replays of traced episodes (LLM and JAX seats), the pages, and the pages in a
real headless browser (Debian's chromium driven by playwright; skipped with the reason where absent)."""

import dataclasses
import json
import re
import shutil

import numpy as np
import pytest
from PIL import Image

from agents.harness import Harness
from agents.llm.scripted import ScriptedBackend
from jaxworld import cli, html_view
from jaxworld.trace import load_records

WORLD = {"max_frames": 600, "move_frames": 6, "view_radius": 2}  # short episodes; the scripted agent walks
# without exploring, so it sees what lies near its path (costs are traced: one program with the harness tests)
TRICKY = "</script><b>bold?</b> café"  # markup and non-ASCII text from a model must show as written


def answer(request):
    """A scripted model that talks first (with text that looks like markup), then grasps what it sees."""
    text = request.messages[-1][1]
    if text.rstrip().endswith("Message:"):
        return TRICKY
    ready = re.findall(r"^([A-Z]+)\. send a message: (?!<your message>)", text, re.M)
    if ready and "frame 0/" in text:
        return ready[0]
    grasp = re.findall(r"^([A-Z]+)\. go grasp", text, re.M)
    if grasp:
        return f"Thought: the nearest object first.\nAction: {grasp[0]}"
    return "Thought: look around.\nAction: A" if "frame 0/" not in text else "B"


def run(folder, agents, backends=None, episodes=2):
    cfg = {"name": "view", "split": "tdw24-test", "episodes": episodes, "batch_size": 2, "style": "compact",
           "agents": agents, "world": WORLD, "output": str(folder), "trace_prompts": True,
           "sampling": {"temperature": 0.0, "max_tokens": 4}}
    Harness(cfg, backends or {}).run(progress=False)
    return str(folder)


@pytest.fixture(scope="module")
def llm_run(tmp_path_factory):
    """CoELA (an LLM seat on a scripted model) with a heuristic partner: messages, prompts, JAX decisions."""
    return run(tmp_path_factory.mktemp("llm"), [{"planner": "coela", "backend": "m"}, {"planner": "heuristic"}],
               {"m": ScriptedBackend(answer)})


@pytest.fixture(scope="module")
def jax_run(tmp_path_factory):
    return run(tmp_path_factory.mktemp("jax"), [{"planner": "heuristic"}, {"planner": "random"}], episodes=1)


def test_replay_reproduces_every_traced_decision_frame_and_the_metrics(llm_run, jax_run):
    for folder in (llm_run, jax_run):
        for rec in load_records(folder):
            rp = html_view.replay(rec)  # raises on any disagreement with the trace
            assert len(rp.at) == len(rec.decisions) and min(rp.at) >= 0
            for d, k in zip(rec.decisions, rp.at):
                s = rp.states[k]
                assert int(s.frame) == d.frame
                assert s.skill[d.agent] == 0 and s.busy[d.agent] == 0  # the agent was deciding there
            last = rp.states[-1]
            assert int(last.frame) == rec.metrics["frames"]
            assert int((last.obj_delivered & ~last.obj_is_container).sum()) == rec.metrics["delivered"]
            assert rp.params.max_frames == WORLD["max_frames"]


def test_replay_names_the_decision_where_trace_and_world_disagree(llm_run):
    rec = load_records(llm_run)[0]
    moved = dataclasses.replace(rec.decisions[3], frame=rec.decisions[3].frame + 1)
    bad = dataclasses.replace(rec, decisions=rec.decisions[:3] + [moved] + rec.decisions[4:])
    with pytest.raises(html_view.ReplayError, match=r"decision 3 \(.*\) is traced at frame"):
        html_view.replay(bad)
    with pytest.raises(html_view.ReplayError, match="traced decisions left"):
        html_view.replay(dataclasses.replace(rec, decisions=rec.decisions + [rec.decisions[-1]]))
    with pytest.raises(html_view.ReplayError, match="world version 99"):
        html_view.replay(dataclasses.replace(rec, world_version=99))
    with pytest.raises(html_view.ReplayError, match="unknown world params"):
        html_view.replay(dataclasses.replace(rec, params={**rec.params, "gravity": 1}))


def test_view_writes_an_index_and_self_contained_pages(llm_run, tmp_path, capsys):
    out = tmp_path / "site" / "index.html"
    assert cli.main(["view", llm_run, "-o", str(out)]) == 0
    recs = load_records(llm_run)
    index = out.read_text()
    for rec in recs:
        assert f'href="{rec.episode_id}.html"' in index and rec.status in index
        page = (tmp_path / "site" / f"{rec.episode_id}.html").read_text()
        # Self-contained: no stylesheet, script or image from elsewhere, no fetch.
        assert not re.search(r"<link|<img|<iframe|src=|fetch\(|XMLHttpRequest|url\(", page)
        assert not re.search(r"https?://(?!www\.w3\.org/2000/svg)", page)
        # The trace's text rides as JSON that cannot close the script element.
        assert "</script><b>" not in page and page.count("</script>") == 2
        data = json.loads(re.search(r'id="episode-data">(.*?)</script>', page, re.S).group(1))
        assert [d["frame"] for d in data["decisions"]] == [d.frame for d in rec.decisions]
        assert data["static"]["objects"][0]["id"] > 0 and len(data["static"]["rooms"]) >= 6
    assert TRICKY in json.dumps([m.text for r in recs for d in r.decisions for m in d.received], ensure_ascii=False)
    one = tmp_path / "one.html"
    assert cli.main(["view", llm_run, recs[0].episode_id, "-o", str(one)]) == 0
    assert "all episodes" not in one.read_text()  # a lone page links to no index
    assert cli.main(["view", llm_run, "tw1-f00-p0000000-l0-enough-food", "-o", str(one)]) == 2
    assert "is not in the traces of" in capsys.readouterr().err
    assert cli.main(["view", str(tmp_path / "empty"), "-o", str(one)]) == 2
    assert "no traces-*.jsonl" in capsys.readouterr().err


def test_render_draws_a_traced_llm_episode(llm_run, tmp_path):
    rec = load_records(llm_run)[0]
    gif = tmp_path / "llm.gif"
    assert cli.main(["render", rec.episode_id, "--trace", llm_run, "-o", str(gif)]) == 0
    assert Image.open(gif).n_frames == len(html_view.replay(rec).states)
    assert cli.main(["render", rec.episode_id, "move_frames=3", "--trace", llm_run, "-o", str(gif)]) == 2


# -- in a real browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install -y chromium; .ci/run installs it)")
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def site(llm_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("site") / "index.html"
    html_view.write_run(llm_run, str(out))
    return out


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1400, "height": 950})
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda r: errors.append(f"request {r.url}") if not r.url.startswith("file:") else None)
    page.goto(url)
    return page, errors


def test_page_in_a_browser_scrubs_through_decisions(browser, site, tmp_path):
    index, errors = open_page(browser, site.as_uri())
    links = index.locator("#episodes a")
    assert links.count() == 2
    links.first.click()
    page = index
    page.wait_for_selector("#map .agent")
    n = int(page.locator("#scrub").get_attribute("max")) + 1
    assert n > 5 and page.evaluate("document.body.dataset.decision") == "0"
    first_map = page.inner_html("#map")
    frames = []
    for i in range(n):
        if i:
            page.keyboard.press("ArrowRight")
        assert page.evaluate("document.body.dataset.decision") == str(i)
        frames.append(int(re.search(r"frame (\d+)", page.inner_text("#pos")).group(1)))
    assert frames == sorted(frames) and frames[-1] > frames[0]
    assert page.inner_html("#map") != first_map
    # The slider jumps; the decision panel follows.
    page.locator("#scrub").fill(str(n // 2))
    assert page.evaluate("document.body.dataset.decision") == str(n // 2)
    assert page.locator("#decision .card").count() >= 2 and "outcome" in page.inner_text("#decision")
    assert page.locator("#memory table tr").count() > 1  # what the deciding agent knows
    # Objects are named with their ids on the map; messages show as bubbles, text as written.
    names = page.locator("#map .target text, #map .container text").all_text_contents()
    assert names and all(re.fullmatch(r"[a-z_]+ \d+( \[\d\])?", t) for t in names)
    assert TRICKY in page.locator("#chat .bubble").all_inner_texts()
    page.locator("#memview").check()
    assert "remembers it" in page.locator("#map").text_content()
    shot = tmp_path / "page.png"
    page.screenshot(path=str(shot), full_page=True)
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[0] > 500 and img.shape[1] > 1000
    assert len(np.unique(img.reshape(-1, 3)[::13], axis=0)) > 50  # a drawing, not a blank page
    assert (img.reshape(-1, 3) != 255).any(1).mean() > 0.3
    assert errors == []
    page.close()


def test_an_aborted_episode_replays_to_its_traced_end(tmp_path):
    folder = tmp_path / "aborted"  # random agents try skills that cannot start: invalid actions
    cfg = {"name": "view", "split": "tdw24-test", "episodes": 1, "batch_size": 2, "agents": [{"planner": "random"}],
           "world": WORLD, "output": str(folder), "max_invalid": 2}
    Harness(cfg, {}).run(progress=False)
    rec = load_records(str(folder))[0]
    assert rec.status == "aborted"
    rp = html_view.replay(rec)
    assert int(rp.states[-1].frame) == rec.metrics["frames"] < WORLD["max_frames"]
    page = html_view.episode_page(rp)
    assert '"status": "aborted"' in page
