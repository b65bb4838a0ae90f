"""Turn a model's answer into a menu option. LLM output is untrusted: bounded, never evaluated.

`parse(menu, answer)` tries, in order:
1. the exact text of an option (case and surrounding whitespace ignored; `B. <text>` counts too);
2. an option letter: `B`, `B.`, `(B)`, `Option B`, `action B` (at the start, or after those words);
3. the `<name> (id)` of an option;
and a `send a message: ...` answer becomes the open message option with that text.
It never picks at random: a failure is returned as such and the caller decides the fallback.
"""

from __future__ import annotations

import dataclasses
import enum
import re
import unicodedata

from jaxworld.text.menu import MESSAGE_PREFIX, Command, Option

MAX_ANSWER_CHARS = 4096  # only this much of an answer is read
MAX_MESSAGE_CHARS = 500


class ParseStatus(str, enum.Enum):
    OK = "ok"
    EMPTY = "empty"
    NO_OPTION = "no_option"
    SEVERAL_OPTIONS = "several_options"
    UNKNOWN_OBJECT = "unknown_object"
    EMPTY_MESSAGE = "empty_message"


@dataclasses.dataclass(frozen=True)
class ParseResult:
    status: ParseStatus
    option: Option | None = None
    command: Command | None = None
    how: str = ""  # which rule matched: exact, letter, mention, message

    @property
    def ok(self) -> bool:
        return self.status is ParseStatus.OK


_LETTER_START = re.compile(r"^\s*[\(\[]?([A-Z]{1,2})(?:[\.\):\]]|\s|$)")
_LETTER_WORD = re.compile(r"\b(?:option|action|answer|choice)\s*[:#\-]?\s*[\(\[]?([A-Z]{1,2})\b[\)\]]?", re.I)
_MENTION = re.compile(r"<([^<>\n]{1,40})>\s*\((\d{1,9})\)")
_SPACES = re.compile(r"\s+")


def clean(answer: str) -> str:
    """Bound the length, drop control characters (keeping newlines and tabs), normalise unicode."""
    if not isinstance(answer, str):
        answer = "" if answer is None else str(answer)
    answer = unicodedata.normalize("NFKC", answer[:MAX_ANSWER_CHARS])
    return "".join(ch for ch in answer if ch in "\n\t" or unicodedata.category(ch)[0] != "C")


def _norm(text: str) -> str:
    return _SPACES.sub(" ", text).strip().strip(".").strip().lower()


def _ok(option: Option, how: str, text: str | None = None) -> ParseResult:
    cmd = option.command if text is None else option.command._replace(text=text)
    return ParseResult(ParseStatus.OK, option, cmd, how)


def _message(option: Option, body: str) -> ParseResult:
    body = body.strip().strip('"').strip()[:MAX_MESSAGE_CHARS].strip()
    if not body or body == "<your message>":
        return ParseResult(ParseStatus.EMPTY_MESSAGE, option, None, "message")
    return _ok(option, "message", body)


_SHORT_TEXTS: dict[str, bool] = {}


def _may_read_as_letter(text: str) -> bool:
    """Whether an option's text, or its line `X. text`, could normalise (`_norm`) to one or two
    characters, and so match a bare letter answer exactly. Memoised: menus repeat texts.

    A line `X. text` keeps `X.` and every character of the text between the first and the last one that
    is neither white space nor a dot; so it is at least 3 characters long when the text has such a one.
    """
    hit = _SHORT_TEXTS.get(text)
    if hit is None:
        if len(_SHORT_TEXTS) >= 1 << 16:
            _SHORT_TEXTS.clear()
        hit = len(_norm(text)) <= 2 or not text.replace(".", "").strip()
        _SHORT_TEXTS[text] = hit
    return hit


def _bare_letter(menu: list[Option], answer: str) -> ParseResult | None:
    """The result of the rules for the commonest answer, a bare option letter of the menu (`B`), without
    normalising every option text on each call; None when the rules themselves must decide.

    Why it is the same: such an answer is its own clean form, and its normal form is itself lower-cased;
    it cannot hold a message, nor an `option`/`action` word; so the rules give the option of that letter
    (rule 2) unless rule 1 finds an option whose text or line normalises to the answer, which needs a
    text that `_may_read_as_letter` (then the rules decide).
    """
    if 0 < len(answer) <= 2 and answer.isascii() and answer.isalpha() and answer.isupper():
        hit = None
        for o in menu:
            if o.letter == answer:
                hit = o
            if not o.open_message and _may_read_as_letter(o.text):
                hit = None
                break
        else:
            if hit is not None:
                if hit.open_message:
                    return ParseResult(ParseStatus.EMPTY_MESSAGE, hit, None, "letter")
                return ParseResult(ParseStatus.OK, hit, hit.command, "letter")
    return None


def parse(menu: list[Option], answer: str) -> ParseResult:
    """The option an answer chooses, or a named failure. Never raises on any string."""
    fast = _bare_letter(menu, answer)
    return fast if fast is not None else _by_rules(menu, answer)


def _by_rules(menu: list[Option], answer: str) -> ParseResult:
    """parse, by the rules of the module docstring, in order."""
    text = clean(answer)
    if not text.strip():
        return ParseResult(ParseStatus.EMPTY)
    by_letter = {o.letter: o for o in menu}
    open_msg = next((o for o in menu if o.open_message), None)
    first_line = text.strip().splitlines()[0]

    # 1. Exact option text, with or without its letter.
    for candidate in (text, first_line):
        n = _norm(candidate)
        for o in menu:
            if not o.open_message and n in (_norm(o.text), _norm(o.line())):
                return _ok(o, "exact")

    # A message written out in the answer ("send a message: ..." possibly after a letter).
    stripped = _LETTER_START.sub("", first_line, count=1) if _LETTER_START.match(first_line) else first_line
    for candidate in (first_line, stripped, text):
        low = candidate.lower()
        at = low.find(MESSAGE_PREFIX)
        if open_msg is not None and at >= 0 and at < 40:
            return _message(open_msg, candidate[at + len(MESSAGE_PREFIX):])

    # 2. Option letters.
    found = []
    m = _LETTER_START.match(text)
    if m and (m.group(1) in by_letter or len(m.group(1)) == 1):
        found.append(m.group(1))
    found += [g.upper() for g in _LETTER_WORD.findall(text)]
    found = list(dict.fromkeys(found))
    if found:
        valid = [f for f in found if f in by_letter]
        if len(valid) == 1:
            o = by_letter[valid[0]]
            if o.open_message:
                return ParseResult(ParseStatus.EMPTY_MESSAGE, o, None, "letter")
            return _ok(o, "letter")
        if len(valid) > 1:
            return ParseResult(ParseStatus.SEVERAL_OPTIONS, None, None, "letter")
        if m is None or len(text.strip()) <= 12:
            return ParseResult(ParseStatus.NO_OPTION, None, None, "letter")

    # 3. `<name> (id)` mentions.
    mentions = {f"<{name.strip()}> ({num})" for name, num in _MENTION.findall(text)}
    if mentions:
        hits = [o for o in menu if mentions & set(o.mentions)]
        if len(hits) > 1:
            # Prefer the option that names every mention (e.g. a put-in naming object and container).
            full = [o for o in hits if set(o.mentions) <= mentions and mentions <= set(o.mentions)]
            hits = full if len(full) == 1 else hits
        if len(hits) == 1:
            return _ok(hits[0], "mention")
        if len(hits) > 1:
            return ParseResult(ParseStatus.SEVERAL_OPTIONS, None, None, "mention")
        return ParseResult(ParseStatus.UNKNOWN_OBJECT, None, None, "mention")
    return ParseResult(ParseStatus.NO_OPTION)
