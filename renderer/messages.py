"""Mitsuba's error messages as one line a user can read."""
import re

# Mitsuba prefixes each level of a nested error with its source location, "[parser.cpp:1718] ".
_WHERE = re.compile(r"\[[\w./-]+\.(?:cpp|h|py):\d+\]\s*")


def reason(e: BaseException) -> str:
    """An exception's whole message as one line, without Mitsuba's source locations: nothing is cut, so
    the innermost reason of a nested Mitsuba error (after its last colon) stays."""
    text = _WHERE.sub("", str(e))
    return " ".join(text.split()) or type(e).__name__
