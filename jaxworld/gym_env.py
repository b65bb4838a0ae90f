"""Gymnasium faces of the world: `jaxworld/Transport-v1` (one episode) and a vector form (a batch in JAX).

An env step is a decision round: the deciding agents' actions start, then the world advances until some
agent must decide again (the TDW-MAT stepping rule). Observation: for each agent its text (the rendering
with its menu; UTF-8 text such as a partner's "café" arrives as written), the number of menu entries, an
`action_mask` over menu indices, whether it must decide now, and structured arrays from its memory.
Action: one menu index per agent (ignored for agents that are not deciding), or, through `step_text`, one
answer string per agent that goes through `jaxworld.text.parse`.

    import gymnasium
    env = gymnasium.make("jaxworld:jaxworld/Transport-v1", split="tdw24-test")   # no import needed first
    venv = gymnasium.make_vec("jaxworld:jaxworld/Transport-v1", num_envs=64)      # TransportVectorEnv

(`jaxworld:` makes gymnasium import the package, which registers the ids; after `import jaxworld` the
plain id works too. Gymnasium 1.x has no plugin entry points, so the prefix is the way.)
"""

from __future__ import annotations

import functools
import string

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from jaxworld import dynamics, episodes
from jaxworld import types as T
from jaxworld.text import host as H
from jaxworld.text import menu as M
from jaxworld.text import parse as P
from jaxworld.text import render as R

MAX_MENU = 32
MAX_TEXT = 16384
SAMPLE_CHARSET = "".join(sorted(frozenset(string.printable) - set("\x0b\x0c\r")))  # what sample() draws


def compiled(params: T.Params):
    """Jitted reset and decision step, single-episode and batched, for the world `params` (programs are
    shared by worlds that differ in their costs only)."""
    fns = _compiled(params.static())
    return {k: (f if k == "metrics_batch" else functools.partial(f, params=params)) for k, f in fns.items()}


@functools.lru_cache(maxsize=8)
def _compiled(static: T.Params):
    del static  # the cache key; the costs are the params argument
    reset, sud = dynamics.reset, lambda s, a, params: dynamics.step_until_decision(s, a, params)
    return {
        "reset": jax.jit(lambda spec, params: reset(spec, params)),
        "sud": jax.jit(sud),
        "reset_batch": jax.jit(lambda spec, params: jax.vmap(lambda sp: reset(sp, params))(spec)),
        "sud_batch": jax.jit(lambda s, a, params: jax.vmap(lambda s_, a_: sud(s_, a_, params))(s, a)),
        "metrics_batch": jax.jit(jax.vmap(dynamics.metrics)),
    }


def _allowed(ch: str) -> bool:
    return ch.isprintable() or ch in "\n\t"


class UnicodeText(spaces.Text):
    """A Text space of any printable Unicode (plus newlines and tabs): observations carry what the agents
    wrote, "café" included. It samples from ASCII (`SAMPLE_CHARSET`), which it contains."""

    def contains(self, x) -> bool:
        return isinstance(x, str) and self.min_length <= len(x) <= self.max_length and all(map(_allowed, x))

    def __repr__(self) -> str:
        return f"UnicodeText({self.min_length}, {self.max_length})"


def _clean(text: str) -> str:
    """The text as an observation: control characters other than newline and tab become '?'."""
    if text.replace("\n", "").replace("\t", "").isprintable():  # the common case: nothing to replace
        return text[:MAX_TEXT]
    return "".join(ch if _allowed(ch) else "?" for ch in text)[:MAX_TEXT]


def action_mask(menu_size: int, deciding: bool) -> np.ndarray:
    """int8[MAX_MENU]: 1 for the menu indices an agent may take. An agent that is not deciding has only
    index 0 marked (its action is ignored whatever it is), so that masked samplers always have a choice."""
    mask = np.zeros(MAX_MENU, np.int8)
    if deciding and menu_size:
        mask[:menu_size] = 1
    else:
        mask[0] = 1
    return mask


def agent_space(params: T.Params) -> spaces.Dict:
    O, R_ = T.NUM_OBJECTS, T.MAX_ROOMS
    return spaces.Dict({
        "text": UnicodeText(max_length=MAX_TEXT, min_length=0, charset=SAMPLE_CHARSET),
        "menu_size": spaces.Discrete(MAX_MENU + 1),
        "action_mask": spaces.MultiBinary(MAX_MENU),
        "decide": spaces.Discrete(2),
        "known": spaces.MultiBinary(O),
        "object_state": spaces.Box(0, len(T.MemState) - 1, (O,), np.int32),
        "object_room": spaces.Box(-1, R_ - 1, (O,), np.int32),
        "room_status": spaces.Box(0, 2, (R_,), np.int32),
        "hands": spaces.Box(-1, O - 1, (2,), np.int32),
        "room": spaces.Box(0, R_ - 1, (), np.int32),
        "frame": spaces.Box(0, params.max_frames, (), np.int32),
    })


def _as_seen(state: T.State) -> T.State:
    """The state as its texts should tell it: a skill whose outcome is set but whose agent is still busy
    with it (an explore ends with its outcome in its first frame, then takes explore_frames) is running,
    not yet a success, in the agent's history. (Only agents that are not deciding can be in that state.)"""
    waiting = (state.skill == T.Skill.NONE) & (state.busy > 0) & (state.hist_count > 0)
    if not bool(jnp.any(waiting)):
        return state
    slot = (state.hist_count - 1) % T.HISTORY_LEN
    last = jnp.arange(T.HISTORY_LEN)[None, :] == slot[:, None]
    hist = jnp.where(waiting[:, None] & last, int(T.Outcome.RUNNING), state.hist_outcome)
    return state._replace(hist_outcome=hist)


def commands_to_action(commands: list[M.Command | None], params: T.Params) -> T.Action:
    """Host commands of one episode (None = nothing) -> an Action."""
    return M.command_arrays({(a,): c for a, c in enumerate(commands) if c is not None},
                            (params.num_agents,), params)


class TransportEnv(gymnasium.Env):
    """One episode of the transport world, stepped decision round by decision round."""

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, split: str = "train", episode_id: str | None = None, params: T.Params | None = None,
                 style: str = "full", allow_message: bool = False, render_mode: str | None = None):
        episodes.check_split(split)
        if style not in R.STYLES:
            raise ValueError(f"unknown text style {style!r}; allowed: {', '.join(R.STYLES)}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; allowed: {self.metadata['render_modes']}")
        if episode_id is not None:
            episodes.parse_id(episode_id)
        self.params = params or T.Params()
        self.split, self.episode_id, self.style, self.allow_message = split, episode_id, style, allow_message
        self.render_mode = render_mode
        self.agents = list(T.AGENT_NAMES[: self.params.num_agents])
        self.observation_space = spaces.Dict({name: agent_space(self.params) for name in self.agents})
        self.action_space = spaces.MultiDiscrete([MAX_MENU] * self.params.num_agents)
        self._fns = compiled(self.params)
        self.state = None
        self.menus: list[list[M.Option]] = []

    # -- helpers
    def _pick_id(self, options) -> str:
        if options and options.get("episode_id"):
            episodes.parse_id(options["episode_id"])
            return options["episode_id"]
        if self.episode_id is not None:
            return self.episode_id
        size = episodes.split_size(self.split)
        index = int(self.np_random.integers(size if size else 2**31 - 1))
        return episodes.split_ids(self.split, 1, start=index)[0]

    def _observe(self):
        host = H.HostBatch(_as_seen(self.state), self.params, batched=False)
        ep = host.episode(0)
        deciding = host.needs_decision()[0]
        self.menus = [M.build_menu(ep, a, self.allow_message)[:MAX_MENU] for a in range(self.params.num_agents)]
        obs = {}
        for a, name in enumerate(self.agents):
            obs[name] = {
                "text": _clean(R.render(ep, a, self.params, self.menus[a], self.style)),
                "menu_size": len(self.menus[a]),
                "action_mask": action_mask(len(self.menus[a]), bool(deciding[a])),
                "decide": int(deciding[a]),
                "known": np.asarray(ep["mem_known"][a], np.int8),
                "object_state": np.asarray(ep["mem_state"][a], np.int32),
                "object_room": np.asarray(ep["mem_room"][a], np.int32),
                "room_status": np.asarray(ep["room_status"][a], np.int32),
                "hands": np.asarray(ep["hands"][a], np.int32),
                "room": np.asarray(ep["agent_room"][a], np.int32),
                "frame": np.asarray(min(ep["frame"], self.params.max_frames), np.int32),
            }
        return obs, deciding

    def _info(self, deciding, parse_status=None):
        m = dynamics.exact_metrics({k: np.asarray(v).item() for k, v in dynamics.metrics(self.state).items()})
        info = {"episode_id": self.current_id, "deciding": [bool(d) for d in deciding], **m}
        if parse_status is not None:
            info["parse_status"] = parse_status
        return info

    # -- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.current_id = self._pick_id(options)
        spec = jax.tree.map(lambda x: x[0], episodes.specs([self.current_id]))
        self.state = self._fns["reset"](spec)
        obs, deciding = self._observe()
        return obs, self._info(deciding)

    def _advance(self, commands, parse_status=None):
        before = int(dynamics.delivered_targets(self.state))
        self.state = self._fns["sud"](self.state, commands_to_action(commands, self.params))
        obs, deciding = self._observe()
        delivered = int(dynamics.delivered_targets(self.state))
        terminated = delivered >= T.NUM_TARGETS
        truncated = bool(self.state.done) and not terminated
        return obs, float(delivered - before), terminated, truncated, self._info(deciding, parse_status)

    def step(self, action):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action).reshape(-1)
        if action.shape != (self.params.num_agents,):
            raise ValueError(f"action must hold {self.params.num_agents} menu indices, got shape {action.shape}")
        commands = []
        for a, index in enumerate(action.tolist()):
            menu = self.menus[a]
            # An index past the menu is an invalid action: it costs a frame, like any impossible skill.
            commands.append(menu[index].command if 0 <= index < len(menu) else M.Command(T.Skill.NONE))
        return self._advance(commands)

    def step_text(self, answers: dict[str, str]):
        """Step with one answer string per agent name; unparsable answers become invalid actions."""
        commands, status = [], {}
        for a, name in enumerate(self.agents):
            result = P.parse(self.menus[a], answers.get(name, ""))
            status[name] = result.status.value
            commands.append(result.command if result.ok else M.Command(T.Skill.NONE))
        return self._advance(commands, status)

    def render(self):
        if self.render_mode == "ansi":
            from jaxworld.ascii_map import state_text

            return state_text(jax.tree.map(np.asarray, self.state))
        if self.render_mode == "rgb_array":
            from jaxworld.viewer import draw_state

            return np.asarray(draw_state(jax.tree.map(np.asarray, self.state), self.params))
        return None


class TransportVectorEnv(gymnasium.vector.VectorEnv):
    """A batch of episodes kept in JAX: one jitted, vmapped decision round per step.

    Texts are rendered for the deciding agents only (others get ""). Finished episodes restart at the
    next step with the next episode of the split (gymnasium's next-step autoreset). `info` holds each
    episode's id and metrics (`dynamics.metrics`: transport_rate, success, delivered, frames, decisions,
    messages, invalid_actions), arrays over the batch, after every step. The vector entry point of
    `jaxworld/Transport-v1`: `gymnasium.make_vec("jaxworld:jaxworld/Transport-v1", num_envs=8)`.
    """

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, split: str = "train", params: T.Params | None = None,
                 style: str = "full", allow_message: bool = False, render_mode: str | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        episodes.check_split(split)
        if style not in R.STYLES:
            raise ValueError(f"unknown text style {style!r}; allowed: {', '.join(R.STYLES)}")
        if render_mode is not None:
            raise ValueError(f"TransportVectorEnv draws nothing; render_mode must be None, got {render_mode!r}")
        self.render_mode = None
        self.num_envs, self.split, self.style, self.allow_message = num_envs, split, style, allow_message
        self.params = params or T.Params()
        self.agents = list(T.AGENT_NAMES[: self.params.num_agents])
        self.single_observation_space = spaces.Dict({n: agent_space(self.params) for n in self.agents})
        self.single_action_space = spaces.MultiDiscrete([MAX_MENU] * self.params.num_agents)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self._fns = compiled(self.params)
        self._next = 0
        self.state = None

    def _take_ids(self, n):
        size = episodes.split_size(self.split)
        out = []
        for _ in range(n):
            index = self._next if size is None else self._next % size
            out.append(episodes.split_ids(self.split, 1, start=index)[0])
            self._next += 1
        return out

    def _observe(self):
        host = H.HostBatch(self.state, self.params)
        deciding = host.needs_decision()
        self.menus = {}
        texts = {name: [] for name in self.agents}
        for e in range(self.num_envs):
            ep = None
            for a, name in enumerate(self.agents):
                if deciding[e, a]:
                    ep = ep or host.episode(e)
                    menu = M.build_menu(ep, a, self.allow_message)[:MAX_MENU]
                    self.menus[e, a] = menu
                    texts[name].append(_clean(R.render(ep, a, self.params, menu, self.style)))
                else:
                    texts[name].append("")
        a_ = host.arrays
        obs = {}
        for a, name in enumerate(self.agents):
            sizes = [len(self.menus.get((e, a), [])) for e in range(self.num_envs)]
            obs[name] = {
                "text": tuple(texts[name]),
                "menu_size": np.array(sizes),
                "action_mask": np.stack([action_mask(n, bool(deciding[e, a])) for e, n in enumerate(sizes)]),
                "decide": deciding[:, a].astype(np.int64),
                "known": a_["mem_known"][:, a].astype(np.int8),
                "object_state": a_["mem_state"][:, a],
                "object_room": a_["mem_room"][:, a],
                "room_status": a_["room_status"][:, a],
                "hands": a_["hands"][:, a],
                "room": a_["agent_room"][:, a],
                "frame": np.minimum(a_["frame"], self.params.max_frames),
            }
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._next = 0 if seed is None else int(seed)
        self.ids = self._take_ids(self.num_envs)
        self.state = self._fns["reset_batch"](episodes.specs(self.ids))
        self._done = np.zeros(self.num_envs, bool)
        return self._observe(), self._info()

    def _info(self) -> dict:
        """Each episode's id and metrics, as arrays over the batch (rates exact from the integer counts)."""
        m = dynamics.exact_metrics({k: np.asarray(v) for k, v in
                                    jax.device_get(self._fns["metrics_batch"](self.state)).items()})
        return {"episode_id": list(self.ids), **m}

    def step(self, actions):
        actions = np.asarray(actions).reshape(self.num_envs, self.params.num_agents)
        commands = {
            (e, a): self.menus[e, a][i].command
            for e in range(self.num_envs) for a, i in enumerate(actions[e].tolist())
            if (e, a) in self.menus and 0 <= i < len(self.menus[e, a])
        }
        batch_action = M.command_arrays(commands, (self.num_envs, self.params.num_agents), self.params)
        before = np.asarray(jax.vmap(dynamics.delivered_targets)(self.state))
        was_done = self._done.copy()
        self.state = self._fns["sud_batch"](self.state, batch_action)
        if was_done.any():  # next-step autoreset: these episodes restart and ignore this step's actions
            fresh_ids = self._take_ids(int(was_done.sum()))
            fresh = self._fns["reset_batch"](episodes.specs(fresh_ids))
            rows = jnp.asarray(np.flatnonzero(was_done))
            self.state = jax.tree.map(lambda s, f: s.at[rows].set(f), self.state, fresh)
            for r, eid in zip(np.flatnonzero(was_done), fresh_ids):
                self.ids[r] = eid
        delivered = np.asarray(jax.vmap(dynamics.delivered_targets)(self.state))
        done = np.asarray(self.state.done)
        terminated = (delivered >= T.NUM_TARGETS) & ~was_done
        truncated = done & ~terminated & ~was_done
        reward = np.where(was_done, 0.0, delivered - before).astype(np.float32)
        self._done = done
        return self._observe(), reward, terminated, truncated, self._info()

