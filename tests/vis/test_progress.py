"""One logging set-up for every command (``-v`` / ``-q``), and progress bars on a terminal only:
:mod:`mirascene.vis.progress` and its wiring in :func:`mirascene.cli.app.main`."""

from __future__ import annotations

import io
import logging
import sys
import types

import pytest

import mirascene.cli.app as cli
from mirascene.vis.progress import LOGGER, configure_logging, progress, progress_enabled


class Terminal(io.StringIO):
    """A stderr that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@pytest.fixture(autouse=True)
def restore_logging():
    logger = logging.getLogger(LOGGER)
    state = logger.level, list(logger.handlers), logger.propagate
    yield
    logger.setLevel(state[0])
    logger.handlers[:] = state[1]
    logger.propagate = state[2]


@pytest.mark.parametrize(
    "verbosity, level",
    [(-3, logging.ERROR), (-1, logging.ERROR), (0, logging.WARNING), (1, logging.INFO), (2, 10)],
)
def test_levels_and_one_handler(verbosity, level, monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    assert configure_logging(verbosity) == level
    assert configure_logging(verbosity) == level  # again: the handler is replaced, not added
    log = logging.getLogger(f"{LOGGER}.some.module")
    log.info("an info")
    log.warning("a warning")
    log.error("an error")
    lines = err.getvalue().splitlines()
    expected = [
        m for lv, m in ((20, "an info"), (30, "a warning"), (40, "an error")) if lv >= level
    ]
    assert [line.split(": ", 1)[1] for line in lines] == expected
    prefix = f"{LOGGER}.some.module" if level == logging.DEBUG else "mira-scene"
    assert all(line.startswith(f"{prefix}: ") for line in lines), lines


def test_bars_only_on_a_terminal(monkeypatch):
    configure_logging(0)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert not progress_enabled()
    assert list(progress(range(3), desc="work")) == [0, 1, 2]
    assert sys.stderr.getvalue() == ""  # a log file or CI gets no bar

    monkeypatch.setattr(sys, "stderr", Terminal())
    assert progress_enabled() and not progress_enabled(quiet=True)
    assert list(progress(range(3), desc="work", file=sys.stderr)) == [0, 1, 2]
    assert "work" in sys.stderr.getvalue() and "3/3" in sys.stderr.getvalue()
    configure_logging(-1)  # -q
    assert not progress_enabled()


def _fake_command(monkeypatch) -> list:
    """A command ``fake`` with a ``--quiet`` ("no progress bar") that records its args."""
    seen = []
    module = types.ModuleType("fake_command")

    def register(sub):
        p = sub.add_parser("fake", help="fake")
        p.add_argument("--quiet", action="store_true")
        p.set_defaults(run=lambda args: seen.append(args.quiet) or 0)

    module.register = register
    monkeypatch.setitem(sys.modules, "fake_command", module)
    monkeypatch.setitem(cli.COMMANDS, "fake", ("fake_command", "fake"))
    return seen


@pytest.mark.parametrize(
    "stderr, argv, quiet",
    [
        (Terminal, ["fake"], False),
        (Terminal, ["fake", "--quiet"], True),
        (Terminal, ["-q", "fake"], True),
        (io.StringIO, ["fake"], True),  # not a terminal: no bar
        (io.StringIO, ["-v", "fake"], True),
    ],
)
def test_every_command_s_quiet_follows_the_terminal(monkeypatch, stderr, argv, quiet):
    seen = _fake_command(monkeypatch)
    monkeypatch.setattr(sys, "stderr", stderr())
    assert cli.main(argv) == 0
    assert seen == [quiet]


def test_a_real_command_draws_no_bar_into_a_pipe(tmp_path, capsys):
    argv = ["data", "scenes", "--out", str(tmp_path), "--count", "1", "--preset", "tiny"]
    assert cli.main([*argv, "--sources", "procedural", "--seed", "3"]) == 0
    err = capsys.readouterr().err
    assert "it/s" not in err and "view/s" not in err and "%|" not in err, err


def test_reconstruct_shows_its_predict_bar_on_a_terminal(tmp_path, monkeypatch):
    """The reconstruction's longest stage (predict, object by object) draws a bar on a
    terminal and none into a pipe."""
    argv = ["data", "scenes", "--out", str(tmp_path / "gen"), "--count", "1", "--preset", "tiny"]
    assert cli.main([*argv, "--sources", "procedural", "--seed", "3"]) == 0
    case = next((tmp_path / "gen" / "cases").iterdir())
    for stderr, drawn in ((io.StringIO(), False), (Terminal(), True)):
        monkeypatch.setattr(sys, "stderr", stderr)
        out = ["--out", str(tmp_path / f"out{drawn}"), "--ccm-resolution", "32"]
        assert cli.main(["reconstruct", str(case), "--oracle", *out]) == 0
        assert ("predict" in stderr.getvalue()) == drawn, stderr.getvalue()
