"""Small process-level helpers shared by every layer: interrupts and atomic file writes.

Every file alight writes goes through :func:`atomic_path`: written under a temporary
name in the same folder (``.<stem>.~tmp<random><suffix>``), then renamed, so a killed run
never leaves a half-written file under its final name. A SIGKILL skips the clean-up of
that temporary file; a resumed run removes such leftovers with :func:`remove_stale_temps`.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import tempfile
import threading
from pathlib import Path

#: Marks alight's temporary files: ``.<stem>.~tmp<8 random characters><suffix>``.
TEMP_MARK = ".~tmp"
_TEMP_NAME = re.compile(r"^\..*" + re.escape(TEMP_MARK) + r"[A-Za-z0-9_]{8}(\.[A-Za-z0-9]+)?$")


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


@contextlib.contextmanager
def sigint_handler(handler):
    """``handler(signum, frame)`` answers Ctrl-C (SIGINT) during the block, then the
    previous handler is back. Off the main thread (where signals cannot be set) nothing
    changes. Yields whether it was installed."""
    if threading.current_thread() is not threading.main_thread():
        yield False
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield True
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def interrupts_held(raise_after: bool = True):
    """Hold a Ctrl-C (SIGINT) until the block is done; yields a list that holds the
    signal once one came. After the block: with ``raise_after`` a held Ctrl-C raises
    KeyboardInterrupt, else the caller looks at the list (to write its outputs first).
    For code that must not be cut: C extensions' imports (a KeyboardInterrupt inside
    Dr.Jit's leaves it half-initialised for good), a run folder's first files. An
    exception from the block propagates as is (and wins over a held Ctrl-C). Off the
    main thread (where signals cannot be set) the block runs as is."""
    caught: list[int] = []
    with sigint_handler(lambda signum, frame: caught.append(signum)):
        yield caught
    if caught and raise_after:
        raise KeyboardInterrupt


def _atomic_target(path: Path, suffix: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}{TEMP_MARK}", suffix=suffix, dir=path.parent)
    os.close(fd)
    # mkstemp creates 0600; give the final file the usual permissions (0666 & ~umask)
    # so other tools and users can read the dataset.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """Yield a temporary path beside ``path``; on success rename it to ``path``, on any
    error remove it (the final name never holds a half-written file)."""
    path = Path(path)
    tmp = _atomic_target(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_savefig(fig, path, **savefig_kw) -> None:
    """Save a matplotlib ``Figure`` (no pyplot, no backend switch) atomically to ``path``;
    the format is the path's suffix."""
    path = Path(path)
    with atomic_path(path, path.suffix) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **savefig_kw)


def is_stale_temp(path) -> bool:
    """True for a temporary file of :func:`atomic_path` (by its name)."""
    return bool(_TEMP_NAME.match(Path(path).name))


def remove_stale_temps(folder) -> list[Path]:
    """Delete the temporary files a killed run left anywhere under ``folder`` (only names
    :func:`atomic_path` makes); returns what was removed. For resuming: no other process
    may be writing into ``folder`` at the time."""
    removed = []
    root = Path(folder)
    if not root.is_dir():
        return removed
    for p in sorted(root.rglob(f"*{TEMP_MARK}*")):
        if p.is_file() and is_stale_temp(p):
            p.unlink()
            removed.append(p)
    return removed
