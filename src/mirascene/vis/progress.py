"""Progress bars and log messages of every ``mira-scene`` command, set up in one place.

:func:`configure_logging` is called once by :func:`mirascene.cli.app.main` with the global
``-v`` / ``-q`` count: messages of the ``mirascene`` loggers go to stderr as
``mira-scene: <message>``, at WARNING by default, INFO with ``-v``, DEBUG with ``-vv`` and
ERROR with ``-q``. Progress bars (tqdm, :func:`progress`) are drawn only when stderr is a
terminal and ``-q`` is not given, so a log file or CI stays free of them.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterable

__all__ = ["LOGGER", "configure_logging", "progress", "progress_enabled"]

LOGGER = "mirascene"
"""The parent logger of the package (``logging.getLogger(__name__)`` in each module)."""
_HANDLER_NAME = "mirascene-cli"


def configure_logging(verbosity: int = 0) -> int:
    """Send the package's messages to stderr at the level of ``verbosity`` (``-v`` count
    minus ``-q`` count: ``< 0`` ERROR, ``0`` WARNING, ``1`` INFO, ``>= 2`` DEBUG); returns
    the level. Calling it again replaces the handler it installed."""
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(
        max(-1, min(verbosity, 2)), logging.DEBUG
    )
    logger = logging.getLogger(LOGGER)
    for h in [h for h in logger.handlers if h.get_name() == _HANDLER_NAME]:
        logger.removeHandler(h)
    handler = _Stderr()
    handler.set_name(_HANDLER_NAME)
    fmt = "mira-scene: %(message)s" if level > logging.DEBUG else "%(name)s: %(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    return level


class _Stderr(logging.StreamHandler):
    """A stream handler on ``sys.stderr`` as it is at the time of each message."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def progress_enabled(quiet: bool = False) -> bool:
    """Whether to draw progress bars: stderr is a terminal, and neither ``quiet`` (a
    command's own ``--quiet``) nor the global ``-q`` asks for silence."""
    isatty = getattr(sys.stderr, "isatty", None)
    loud = logging.getLogger(LOGGER).getEffectiveLevel() <= logging.WARNING
    return bool(not quiet and loud and isatty is not None and isatty())


def progress(
    iterable: Iterable,
    desc: str | None = None,
    total: int | None = None,
    quiet: bool = False,
    **kwargs,
):
    """``tqdm(iterable, ...)``, drawn only when :func:`progress_enabled` ``(quiet)``."""
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, total=total, disable=not progress_enabled(quiet), **kwargs)
