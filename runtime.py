"""Small process-level helpers shared by long-running verbs."""

from __future__ import annotations


def is_interrupt(e: BaseException | None) -> bool:
    """True for Ctrl-C, also when a library (Mitsuba does, from inside a render)
    re-raised the KeyboardInterrupt as another exception."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False
