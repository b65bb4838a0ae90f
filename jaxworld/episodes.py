"""Episode ids and splits.

An episode id names everything the generator needs, so the same id always regenerates the same episode:

    tw1-f03-p0000007-l1-enough-food
    ^^^ world version, family, floorplan seed, layout seed, container setting, task

Splits:
- ``train``: procedural and unlimited (index -> id), on the training floorplan families;
- ``test``: 1000 fixed episodes on held-out floorplan families;
- ``tdw24-test`` / ``tdw24-train``: the TDW-MAT shape, 2 floorplans x 3 layouts x 2 container settings
  x 2 tasks = 24 episodes each, on test and training families respectively.
"""

from __future__ import annotations

import re

import jax.numpy as jnp
import numpy as np

from jaxworld import generator
from jaxworld import types as T

SPLITS = ("train", "test", "tdw24-test", "tdw24-train")
TEST_SIZE = 1000
_ID = re.compile(r"^tw(\d+)-f(\d+)-p(\d+)-l(\d+)-(enough|rare)-(food|stuff)$")
_SPLIT_CODE = {name: i for i, name in enumerate(SPLITS)}


def episode_id(family: int, floorplan: int, layout: int, containers: int, task: int) -> str:
    return (
        f"tw{T.WORLD_VERSION}-f{family:02d}-p{floorplan:07d}-l{layout}-"
        f"{T.CONTAINER_SETTINGS[containers]}-{T.TASKS[task]}"
    )


def parse_id(eid: str) -> tuple[int, int, int, int, int]:
    """(family, floorplan, layout, containers, task) of an episode id; ValueError when malformed."""
    m = _ID.match(eid) if isinstance(eid, str) else None
    if m is None:
        raise ValueError(
            f"malformed episode id {eid!r}; expected 'tw<version>-f<family>-p<floorplan>-l<layout>-"
            f"<{'|'.join(T.CONTAINER_SETTINGS)}>-<{'|'.join(T.TASKS)}>', e.g. {episode_id(3, 7, 1, 0, 0)!r}"
        )
    version, family, floorplan, layout = (int(m.group(i)) for i in range(1, 5))
    if version != T.WORLD_VERSION:
        raise ValueError(
            f"episode id {eid!r} is from world version {version}; this is version {T.WORLD_VERSION} (ids of "
            f"another version regenerate only under that version's jaxworld)"
        )
    if not 0 <= family < generator.NUM_FAMILIES:
        raise ValueError(f"episode id {eid!r}: family must be in [0, {generator.NUM_FAMILIES - 1}]")
    if floorplan >= 2**31 or layout >= 2**31:
        raise ValueError(f"episode id {eid!r}: floorplan and layout seeds must be below 2**31")
    return family, floorplan, layout, T.CONTAINER_SETTINGS.index(m.group(5)), T.TASKS.index(m.group(6))


def _rng(split: str, index: int) -> np.random.Generator:
    return np.random.default_rng([T.WORLD_VERSION, _SPLIT_CODE[split], index])


def _procedural_id(split: str, index: int, families: tuple[int, ...]) -> str:
    rng = _rng(split, index)
    family = families[int(rng.integers(len(families)))]
    floorplan, layout = (int(v) for v in rng.integers(0, 10**7, size=2))
    return episode_id(family, floorplan, layout, index % 2, (index // 2) % 2)


def _tdw24_ids(split: str, families: tuple[int, ...]) -> list[str]:
    rng = _rng(split, 0)
    fams = rng.choice(families, size=2, replace=False)
    floorplans = rng.integers(0, 10**7, size=2)
    return [
        episode_id(int(f), int(p), layout, containers, task)
        for f, p in zip(fams, floorplans)
        for layout in range(3)
        for containers in range(2)
        for task in range(2)
    ]


def split_size(split: str) -> int | None:
    """Number of episodes in a split (None for the unlimited `train`)."""
    check_split(split)
    return {"train": None, "test": TEST_SIZE, "tdw24-test": 24, "tdw24-train": 24}[split]


def check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; allowed: {', '.join(SPLITS)}")


def split_ids(split: str, count: int | None = None, start: int = 0) -> list[str]:
    """Ids of episodes `start .. start+count-1` of a split (all of a finite split by default)."""
    check_split(split)
    size = split_size(split)
    if count is None:
        if size is None:
            raise ValueError("split 'train' is unlimited: give a count")
        count = size - start
    if count < 0 or start < 0 or (size is not None and start + count > size):
        raise ValueError(f"split {split!r} has {size} episodes; asked for {start}..{start + count - 1}")
    if split == "train":
        return [_procedural_id("train", i, generator.TRAIN_FAMILIES) for i in range(start, start + count)]
    if split == "test":
        return [_procedural_id("test", i, generator.TEST_FAMILIES) for i in range(start, start + count)]
    families = generator.TEST_FAMILIES if split == "tdw24-test" else generator.TRAIN_FAMILIES
    return _tdw24_ids(split, families)[start : start + count]


def specs(ids: list[str]) -> T.EpisodeSpec:
    """A batch EpisodeSpec (leading axis = episodes) for a list of ids."""
    if not ids:
        raise ValueError("no episode ids given")
    cols = np.array([parse_id(e) for e in ids], np.int32).T
    return T.EpisodeSpec(*(jnp.asarray(c) for c in cols))
