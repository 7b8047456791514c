"""Did-you-mean suggestions for misspelt names (stages, params, kinds): no dependencies, so that the
commands which print a name list (``cloudgrid stages NAME``) need nothing else."""

from __future__ import annotations

from typing import Any


def did_you_mean(word: str, choices: Any) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices``, or the list of choices."""
    import difflib  # (only a misspelt name needs it: not imported by a config that validates)

    choices = list(choices)
    close = difflib.get_close_matches(str(word), choices, n=1, cutoff=0.6)
    if close:
        return f" (did you mean {close[0]!r}?)"
    if len(choices) <= 12:
        return f" (expected one of: {', '.join(choices)})"
    return ""
