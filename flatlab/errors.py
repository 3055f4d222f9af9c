"""The error of an invalid scenario, shared by the parser and the resource checks."""

from __future__ import annotations

__all__ = ["ScenarioError", "join_key"]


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

    def __str__(self) -> str:
        if self.key:
            return f"{self.source}: {self.key}: {self.message}"
        return f"{self.source}: {self.message}"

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
