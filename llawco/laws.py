"""Laws: named behavioural principles, kept in a human-editable YAML file.

    laws:
      - name: Prioritize Containers
        description: Fetch a container before collecting several targets, so one trip carries four.
        provenance: [tw1-f03-..., ...]   # the episodes whose failures led to this law

A law file that is missing, empty or malformed is an error, never a silent empty set.
"""

from __future__ import annotations

import dataclasses
import json
import re
import warnings

import yaml

from jaxworld.files import write_text_atomic

MAX_NAME = 60
MAX_DESCRIPTION = 400


class LawWarning(UserWarning):
    """A law answer needed repair (fences, extra text, too many laws, duplicates)."""


@dataclasses.dataclass(frozen=True)
class Law:
    name: str
    description: str
    provenance: tuple[str, ...] = ()
    # What ranked the law (the rules analyst: failed / successful episodes showing its pattern, lift).
    evidence: dict | None = dataclasses.field(default=None, compare=False, hash=False)


def _check(law: Law, where: str) -> Law:
    if not law.name.strip() or not law.description.strip():
        raise ValueError(f"{where}: a law needs a non-empty name and description")
    return law


def save_laws(path: str, laws: list[Law]) -> None:
    """Write a law file atomically (a reader, or an interrupted run, sees the old file or the new one)."""
    data = {"laws": [{"name": l.name, "description": l.description, "provenance": list(l.provenance),
                      **({"evidence": dict(l.evidence)} if l.evidence else {})} for l in laws]}
    write_text_atomic(path, yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=110))


def load_laws(path: str) -> list[Law]:
    """Read a law file; ValueError naming the file and the problem when it is empty or malformed."""
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except FileNotFoundError:
        raise ValueError(f"law file {path!r} does not exist") from None
    except yaml.YAMLError as e:
        raise ValueError(f"law file {path!r} is not valid YAML: {e}") from None
    items = data.get("laws") if isinstance(data, dict) else None
    if not isinstance(items, list) or not items:
        raise ValueError(f"law file {path!r} must hold a non-empty list under 'laws:' (name, description)")
    laws, seen = [], set()
    for i, item in enumerate(items):
        if not isinstance(item, dict) or not isinstance(item.get("name"), str) or not isinstance(item.get("description"), str):
            raise ValueError(f"law file {path!r}: laws[{i}] needs string fields 'name' and 'description'")
        evidence = item.get("evidence")
        if evidence is not None and not isinstance(evidence, dict):
            raise ValueError(f"law file {path!r}: laws[{i}].evidence must be a mapping, got {evidence!r}")
        law = _check(Law(item["name"].strip(), item["description"].strip(),
                         tuple(str(p) for p in item.get("provenance") or ()), evidence), f"{path} laws[{i}]")
        if law.name.lower() in seen:
            raise ValueError(f"law file {path!r}: duplicate law name {law.name!r}")
        seen.add(law.name.lower())
        laws.append(law)
    return laws


def laws_text(laws: list[Law]) -> str:
    """The law set as it appears in prompts."""
    return "\n".join(f"- {l.name}: {l.description}" for l in laws)


_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.S)


def parse_laws(answer: str, k: int, provenance: tuple[str, ...] = ()) -> list[Law]:
    """Laws from a model's answer: a JSON object {name: description} (or a list of {name, description}).

    Tolerant: takes JSON out of code fences or surrounding text, keeps the first `k` laws, merges
    duplicate names; each repair is reported as a LawWarning. Raises ValueError when nothing usable is
    there.
    """
    text = (answer or "")[:20000]
    fenced = _FENCE.search(text)
    if fenced:
        warnings.warn("law answer: JSON taken out of a code fence", LawWarning, stacklevel=2)
        text = fenced.group(1)
    data = None
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        start = min([i for i in (text.find("{"), text.find("[")) if i >= 0], default=-1)
        end = max(text.rfind("}"), text.rfind("]"))
        if start >= 0 and end > start:
            try:
                data = json.loads(text[start: end + 1])
                warnings.warn("law answer: text around the JSON was dropped", LawWarning, stacklevel=2)
            except json.JSONDecodeError:
                data = None
    pairs: list[tuple[str, str]] = []
    if isinstance(data, dict):
        pairs = [(str(n), str(d)) for n, d in data.items() if isinstance(d, (str, int, float))]
    elif isinstance(data, list):
        pairs = [(str(x.get("name", "")), str(x.get("description", ""))) for x in data if isinstance(x, dict)]
    laws, seen = [], {}
    for name, desc in pairs:
        name, desc = name.strip()[:MAX_NAME], desc.strip()[:MAX_DESCRIPTION]
        if not name or not desc:
            continue
        if name.lower() in seen:
            warnings.warn(f"law answer: duplicate law {name!r} merged", LawWarning, stacklevel=2)
            continue
        seen[name.lower()] = True
        laws.append(Law(name, desc, provenance))
    if not laws:
        raise ValueError(f"no usable laws in the answer (expected JSON {{name: description}}): {answer[:200]!r}")
    if len(laws) > k:
        warnings.warn(f"law answer: {len(laws)} laws, kept the first {k}", LawWarning, stacklevel=2)
        laws = laws[:k]
    return laws


def cited_law(thought: str, laws: list[Law]) -> Law | None:
    """The single law a thought cites by its exact name; None if it cites none or several."""
    hits = [l for l in laws if l.name in (thought or "")]
    # A law whose name is part of another cited law's name does not count twice.
    hits = [l for l in hits if not any(l is not o and l.name in o.name for o in hits)]
    return hits[0] if len(hits) == 1 else None
