"""The error of an invalid scenario, shared by the parser and the resource checks."""

from __future__ import annotations

import unicodedata

__all__ = ["ScenarioError", "join_key", "escape_controls", "control_characters"]

#: Unicode categories that can move the cursor or end a line: control characters (C0, DEL,
#: C1) and the line and paragraph separators.
_CONTROL_CATEGORIES = frozenset({"Cc", "Zl", "Zp"})


def control_characters(text: str) -> list[int]:
    r"""Positions in ``text`` of its control characters (C0/C1, DEL, line separators).

    Parameters
    ----------
    text : str

    Returns
    -------
    list of int

    Examples
    --------
    >>> control_characters("a\nb\x00")
    [1, 3]
    """
    return [i for i, c in enumerate(text) if unicodedata.category(c) in _CONTROL_CATEGORIES]


def escape_controls(text: str) -> str:
    r"""``text`` with each control character written as an escape, so it prints on one line.

    A newline becomes ``\n``, a tab ``\t``, other control characters ``\xNN`` or
    ``\uNNNN``; everything else is kept.

    Parameters
    ----------
    text : str

    Returns
    -------
    str

    Examples
    --------
    >>> print(escape_controls("a\nflatlab: error: b\x00"))
    a\nflatlab: error: b\x00
    """
    text = str(text)
    if not control_characters(text):
        return text
    named = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}
    out = []
    for c in text:
        if unicodedata.category(c) not in _CONTROL_CATEGORIES:
            out.append(c)
        elif c in named:
            out.append(named[c])
        else:
            out.append(f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")
    return "".join(out)


class ScenarioError(ValueError):
    """An invalid scenario: names the source, the key path and what is accepted.

    Parameters
    ----------
    source : str
        File path, or ``"<string>"`` / ``"<python>"`` when there is no file.
    key : str
        Key path such as ``"followers[1].distance"``; ``""`` for file-level
        problems (unreadable file, malformed TOML).
    message : str
        What is wrong and what is accepted.
    line : int or None, optional
        Line number in the file, when known (malformed TOML).

    Examples
    --------
    >>> str(ScenarioError("x.toml", "followers[1].distance", "must be > 0, got -0.5"))
    'x.toml: followers[1].distance: must be > 0, got -0.5'
    """

    def __init__(self, source: str, key: str, message: str, *, line: int | None = None):
        super().__init__(source, key, message)
        self.source = source
        self.key = key
        self.message = message
        self.line = line

    def __str__(self) -> str:  # one line whatever the file name, key or values hold
        if self.key:
            return escape_controls(f"{self.source}: {self.key}: {self.message}")
        return escape_controls(f"{self.source}: {self.message}")

    def __reduce__(self):  # keep ``line`` when pickled (e.g. across processes)
        return (_rebuild_error, (self.source, self.key, self.message, self.line))

    def relocated(self, source: str, prefix: str) -> ScenarioError:
        """Return a copy with ``source`` set and ``prefix`` prepended to the key path."""
        return ScenarioError(source, join_key(prefix, self.key), self.message, line=self.line)


def _rebuild_error(source: str, key: str, message: str, line: int | None) -> ScenarioError:
    return ScenarioError(source, key, message, line=line)


def join_key(prefix: str, key: str) -> str:
    """``prefix.key`` (or ``prefix[i]``): a key path one level deeper.

    Parameters
    ----------
    prefix, key : str

    Returns
    -------
    str
    """
    if not prefix:
        return key
    if not key:
        return prefix
    return prefix + key if key.startswith("[") else f"{prefix}.{key}"
