"""Turn a model's answer into a menu option. LLM output is untrusted: bounded, never evaluated.

`clean(answer)` reads at most MAX_ANSWER_CHARS characters of the answer, normalises them (NFKC), drops
control characters (keeping newlines and tabs) and cuts the result to MAX_ANSWER_CHARS again, so that
normalisation cannot grow what the rules read. `parse(menu, answer)` then tries, in order:

1. **exact**: the whole answer, or its first line, is the text of an option or its line `B. <text>`
   (case, runs of white space and dots at either end ignored).
2. **message**: `send a message: ...` within the first 40 characters of the first line (possibly after
   a letter), or of the answer, gives the menu's open message option with the text that follows.
3. **lone letter**: the first line is a letter and nothing else but brackets, quotes, `*` and
   punctuation (`B`, `B.`, `(B)`, `**B**`, `b`; the lines after it are its explanation); a single letter
   that is not on the menu gives `no_option`.
4. **direct references** anywhere in the answer, which must all name one option:
   - **text**: the text of an option, two words or more, found inside the answer between non-word
     characters (`Answer: go to <Office> (1000)`, `I will go to <Office> (1000) now`), ignoring the case
     of ASCII letters and runs of white space; a text found only inside a longer found text does not
     count on its own.
   - **letter**: one or two capital letters standing alone, i.e. not joined to letters, digits or `_`:
     `B`, `B.`, `(B)`, `B) ...`, `Option B`, `I think B`, `The best action is B.`. These are not letters:
     * anything inside a text found above or inside a `<name> (id)` mention;
     * two capitals that are not a letter of the menu (`OK`, `TV`): words;
     * `I` followed by a word or a contraction (`I think`, `I'm`): the pronoun; unless that word is one
       that never follows the pronoun, a conjunction or a third-person verb (`I or B`, `I is best`);
     * `A` followed by a word (`A good choice`): the article; unless that word is one that never follows
       the article, a conjunction or an auxiliary (`A rather than B`, `A is best`, `A would do`), or the
       `A` comes right after a word naming an option (`option A because`, `I choose A for speed`).
     A lower-case letter is read only right after a word naming an option when no word follows it
     (`option b`, `Answer: c`).
   A single capital letter that is not on the menu (`Z`; `I` on a menu of five options) makes the answer
   `no_option`, whatever else it says. One option named: `ok` (`empty_message` for the open message
   option named by its letter); several: `several_options`.
5. **mention**: the `<name> (id)` strings the answer names pick the one option that names them (an
   option naming all of them when several do); none on the menu: `unknown_object`.
6. otherwise `no_option`; a non-string answer is `not_text`, a blank one `empty`.

The rules read references, not meaning: "not B" still names B (with another option named, the answer is
`several_options`). Each rule's work is linear in the length of the (bounded) answer. The parser never
picks at random: a failure is returned as such and the caller decides the fallback.
"""

from __future__ import annotations

import dataclasses
import enum
import re
import string
import unicodedata

from jaxworld.text.menu import MESSAGE_PREFIX, Command, Option

MAX_ANSWER_CHARS = 4096  # only this much of an answer is read, and kept after normalisation
MAX_MESSAGE_CHARS = 500


class ParseStatus(str, enum.Enum):
    OK = "ok"
    EMPTY = "empty"
    NO_OPTION = "no_option"
    SEVERAL_OPTIONS = "several_options"
    UNKNOWN_OBJECT = "unknown_object"
    EMPTY_MESSAGE = "empty_message"
    NOT_TEXT = "not_text"  # the answer is not a string (None, bytes, a number)


@dataclasses.dataclass(frozen=True)
class ParseResult:
    status: ParseStatus
    option: Option | None = None
    command: Command | None = None
    how: str = ""  # which rule matched: exact, message, text, letter, mention

    @property
    def ok(self) -> bool:
        return self.status is ParseStatus.OK


# A leading option label, removed before looking for a written-out message (rule 2).
_LABEL_START = re.compile(r"^\s*[\(\[]?([A-Z]{1,2})(?:[\.\):\]]|\s|$)")
_MENTION = re.compile(r"<([^<>\n]{1,40})>\s*\((\d{1,9})\)")
_SPACES = re.compile(r"\s+")
# Rule 3: a line that is one letter. Rule 4: a letter token; the word naming an option that may come right
# before it (searched in a window ending at the token); what may follow `I` and `A`.
_TOKEN = re.compile(r"(?<!\w)[A-Za-z]{1,2}(?!\w)")
_NAMING = re.compile(r"\b(?:option|action|answer|choice|letter|choose|chose|pick|select)(?:\s+is)?\s*(?P<sep>[:#]?)"
                     r"\s*[\(\[\"'*`]*$", re.I)
_NAMING_WINDOW = 40
_AFTER_WINDOW = 16
_LONE_LETTER = re.compile(r"[\s(\[\"'*`]*([A-Z]{1,2}|[a-z])[\s)\]\"'*`.:!?]*")
_WORD_NEXT = re.compile(r"\s[A-Za-z]{2}")
_CONTRACTION_NEXT = re.compile(r"['\u2019][A-Za-z]")
# Words that follow a letter but never the pronoun `I` (conjunctions, third-person verbs), or never the
# article `A` (those, and auxiliaries): "I or B", "A is best", "A rather than B".
_NEVER_AFTER_I = r"and|or|nor|vs|versus|than|rather\s+than|over|because|since|is|was|seems|looks|sounds"
_NEVER_AFTER_PRONOUN = re.compile(rf"\s(?:{_NEVER_AFTER_I})\b", re.I)
_NEVER_AFTER_ARTICLE = re.compile(rf"\s(?:{_NEVER_AFTER_I}|but|not|then|instead|as|if|unless|would|will|should|could"
                                  r"|might|may|must)\b", re.I)
_ASCII_LOWER = str.maketrans(string.ascii_uppercase, string.ascii_lowercase)  # keeps every index in place


def clean(answer: str) -> str:
    """The part of an answer the rules read: at most MAX_ANSWER_CHARS characters of it are read, normalised
    (NFKC) and freed of control characters (newlines and tabs kept), and at most MAX_ANSWER_CHARS of the
    result kept (normalisation may grow a text up to 18 times). A non-string becomes its str() (None: "")."""
    if not isinstance(answer, str):
        answer = "" if answer is None else str(answer)
    answer = unicodedata.normalize("NFKC", answer[:MAX_ANSWER_CHARS])
    return "".join(ch for ch in answer if ch in "\n\t" or unicodedata.category(ch)[0] != "C")[:MAX_ANSWER_CHARS]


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


def _picked(option: Option, how: str) -> ParseResult:
    """The result of an answer that names one option by rule 3 or 4."""
    if option.open_message:
        return ParseResult(ParseStatus.EMPTY_MESSAGE, option, None, how)
    return _ok(option, how)


_SHORT_TEXTS: dict[str, bool] = {}
_NEEDLES: dict[str, str] = {}
_NORMAL: dict[str, str] = {}


def _normal(text: str) -> str:
    """_norm of an option's text or line, memoised (menus repeat their options)."""
    n = _NORMAL.get(text)
    if n is None:
        if len(_NORMAL) >= 1 << 16:
            _NORMAL.clear()
        n = _NORMAL[text] = _norm(text)
    return n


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


def _needle(text: str) -> str:
    """An option text as rule 4 looks for it in an answer (white space runs as one space, ASCII letters in
    lower case), or "" when it is under two words (one word would match ordinary words). Memoised."""
    needle = _NEEDLES.get(text)
    if needle is None:
        if len(_NEEDLES) >= 1 << 16:
            _NEEDLES.clear()
        needle = _SPACES.sub(" ", text).strip().translate(_ASCII_LOWER)
        needle = needle if " " in needle else ""
        _NEEDLES[text] = needle
    return needle


def _bare_letter(menu: list[Option], answer: str) -> ParseResult | None:
    """The result of the rules for the commonest answer, a bare option letter of the menu (`B`), without
    normalising every option text on each call; None when the rules themselves must decide.

    Why it is the same: such an answer is its own clean form, and its normal form is itself lower-cased;
    it cannot hold a message, and it is a lone letter (rule 3); so the rules give the option of that
    letter unless rule 1 finds an option whose text or line normalises to the answer, which needs a text
    that `_may_read_as_letter` (then the rules decide).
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
    """The option an answer chooses, or a named failure (module docstring). Never raises on any answer."""
    if not isinstance(answer, str):
        return ParseResult(ParseStatus.NOT_TEXT)
    fast = _bare_letter(menu, answer)
    return fast if fast is not None else _by_rules(menu, answer)


def _by_rules(menu: list[Option], answer: str) -> ParseResult:
    """parse, by the rules of the module docstring, in order."""
    text = clean(answer)
    if not text.strip():
        return ParseResult(ParseStatus.EMPTY)
    open_msg = next((o for o in menu if o.open_message), None)
    first_line = text.strip().splitlines()[0]

    # 1. Exact option text, with or without its letter.
    for candidate in (text, first_line):
        n = _norm(candidate)
        for o in menu:
            if not o.open_message and (n == _normal(o.text) or n == _normal(o.line())):
                return _ok(o, "exact")

    # 2. A message written out in the answer ("send a message: ..." possibly after a letter).
    if open_msg is not None:
        stripped = _LABEL_START.sub("", first_line, count=1)
        for candidate in (first_line, stripped, text):
            at = candidate.lower().find(MESSAGE_PREFIX)
            if 0 <= at < 40:
                return _message(open_msg, candidate[at + len(MESSAGE_PREFIX):])

    # 3. A lone letter on the first line.
    lone = _LONE_LETTER.fullmatch(first_line)
    if lone is not None:
        letter = lone.group(1).upper()
        o = next((o for o in menu if o.letter == letter), None)
        if o is not None:
            return _picked(o, "letter")
        if len(letter) == 1:
            return ParseResult(ParseStatus.NO_OPTION, None, None, "letter")

    # 4. Option texts and letters; 5. mentions.
    flat = _SPACES.sub(" ", text)  # every span below indexes this
    mentions = list(_MENTION.finditer(flat))
    return _direct(menu, flat, mentions) or _by_mentions(menu, mentions)


def _direct(menu: list[Option], flat: str, mentions: list[re.Match]) -> ParseResult | None:
    """Rule 4 on the answer with white space runs as single spaces; None when it names no option."""
    texts = _outermost(_text_spans(menu, flat))
    letters, unknown = _letters(menu, flat, sorted([(s, e) for s, e, _ in texts] + [m.span() for m in mentions]))
    if unknown:
        return ParseResult(ParseStatus.NO_OPTION, None, None, "letter")
    named = list(dict.fromkeys([o for _, _, o in texts] + letters))
    how = "text" if texts else "letter"
    if len(named) > 1:
        return ParseResult(ParseStatus.SEVERAL_OPTIONS, None, None, how)
    return _picked(named[0], how) if named else None


def _text_spans(menu: list[Option], flat: str) -> list[tuple[int, int, Option]]:
    """(start, end, option) of every place an option's text (`_needle`) stands in the answer between
    non-word characters."""
    low = flat.translate(_ASCII_LOWER)
    spans = []
    for o in menu:
        needle = "" if o.open_message else _needle(o.text)
        if not needle:
            continue
        at = low.find(needle)
        while at >= 0:
            end = at + len(needle)
            if not (at > 0 and _is_word_char(low[at - 1])) and not (end < len(low) and _is_word_char(low[end])):
                spans.append((at, end, o))
            at = low.find(needle, at + 1)
    return spans


def _is_word_char(ch: str) -> bool:
    return ch.isalnum() or ch == "_"


def _outermost(spans: list[tuple[int, int, Option]]) -> list[tuple[int, int, Option]]:
    """The spans that no other span contains (a text inside a longer found text does not count)."""
    kept, reach = [], -1
    for start, end, o in sorted(spans, key=lambda s: (s[0], -s[1])):
        if end > reach:
            kept.append((start, end, o))
            reach = end
    return kept


def _letters(menu: list[Option], flat: str, masked: list[tuple[int, int]]) -> tuple[list[Option], bool]:
    """The options the answer names by letter (rule 4), in order, and whether it names a single capital
    letter that the menu lacks. `masked`: sorted (start, end) spans whose letters do not count."""
    by_letter = {o.letter: o for o in menu}
    found, unknown, i = [], False, 0
    for m in _TOKEN.finditer(flat):
        start, token = m.start(), m.group()
        # Skip the spans that end before the token: the next one covers it if it starts at or before it.
        while i < len(masked) and masked[i][1] <= start:
            i += 1
        if i < len(masked) and masked[i][0] <= start:
            continue
        if not token.isupper():
            if not (len(token) == 1 and not _WORD_NEXT.match(flat, m.end(), m.end() + _AFTER_WINDOW)
                    and _names_option(flat, start, colon=True)):
                continue
            token = token.upper()
        elif len(token) == 2 and token not in by_letter:
            continue  # a word written in capitals
        elif token in ("A", "I") and not _letter_not_word(flat, token, start, m.end()):
            continue
        if token in by_letter:
            found.append(by_letter[token])
        elif len(token) == 1:
            unknown = True
    return found, unknown


def _letter_not_word(flat: str, token: str, start: int, end: int) -> bool:
    """Whether a capital `A` or `I` at flat[start:end] is an option letter rather than the English word."""
    stop = min(len(flat), end + _AFTER_WINDOW)
    if token == "I":
        if _CONTRACTION_NEXT.match(flat, end, stop):
            return False
        return not _WORD_NEXT.match(flat, end, stop) or bool(_NEVER_AFTER_PRONOUN.match(flat, end, stop))
    return (not _WORD_NEXT.match(flat, end, stop) or bool(_NEVER_AFTER_ARTICLE.match(flat, end, stop))
            or _names_option(flat, start, colon=False))


def _names_option(flat: str, start: int, colon: bool) -> bool:
    """Whether a word naming an option (`option`, `answer is`, `choose`, ...) comes right before
    flat[start] (after a colon too, when `colon`)."""
    m = _NAMING.search(flat, max(0, start - _NAMING_WINDOW), start)
    return m is not None and (colon or m.group("sep") != ":")


def _by_mentions(menu: list[Option], found: list[re.Match]) -> ParseResult:
    """Rule 5 (and 6): the option that names the answer's `<name> (id)` mentions."""
    mentions = {f"<{m.group(1).strip()}> ({m.group(2)})" for m in found}
    if not mentions:
        return ParseResult(ParseStatus.NO_OPTION)
    hits = [o for o in menu if mentions & set(o.mentions)]
    if len(hits) > 1:
        # Prefer the option that names every mention (e.g. a put-in naming object and container).
        full = [o for o in hits if set(o.mentions) == mentions]
        hits = full if len(full) == 1 else hits
    if len(hits) == 1:
        return _ok(hits[0], "mention")
    if len(hits) > 1:
        return ParseResult(ParseStatus.SEVERAL_OPTIONS, None, None, "mention")
    return ParseResult(ParseStatus.UNKNOWN_OBJECT, None, None, "mention")
