"""The ``mira-scene`` entry point: ``--help`` without torch (lazy registration), one line and a
non-zero status for an error escaping a command, ``MIRASCENE_TRACEBACK=1``, and the JSON of
``align-demo``."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import mirascene.cli.app as cli
from mirascene.cli import align_demo

HELP_WITHOUT_TORCH = """
import sys
from mirascene.cli import main
try:
    main(["--help"])
except SystemExit as exit:
    assert exit.code == 0, exit.code
heavy = sorted(m for m in ("torch", "numpy", "scipy", "trimesh") if m in sys.modules)
print("HEAVY=" + ",".join(heavy))
"""


def test_top_level_help_imports_no_torch():
    out = subprocess.run(
        [sys.executable, "-c", HELP_WITHOUT_TORCH], capture_output=True, text=True, check=True
    )
    assert "align-demo" in out.stdout and "reconstruct" in out.stdout
    assert "HEAVY=\n" in out.stdout, out.stdout.splitlines()[-1]


def test_the_listing_is_the_commands_own_help():
    """The one-line help of :data:`COMMANDS` (shown by ``--help``) is what each command
    registers, so the lazy listing cannot drift from the commands."""
    sub = cli.build_parser()._subparsers._group_actions[0]
    registered = {a.dest: a.help for a in sub._choices_actions}
    assert registered == {name: text for name, (_, text) in cli.COMMANDS.items()}


def test_only_the_named_command_is_registered_in_full():
    sub = cli.build_parser(["align-demo"])._subparsers._group_actions[0]
    assert "--max-iterations" in sub.choices["align-demo"].format_help()
    assert "--out" not in sub.choices["train"].format_help()


def _raising(err: BaseException):
    def run(args):
        raise err

    return run


ALIGN = ["align-demo", "--trials", "1", "--points", "50"]


@pytest.mark.parametrize(
    "err, expected",
    [
        (
            ImportError("No module named 'open3d'"),
            "mira-scene align-demo: error: ImportError: No module named 'open3d'",
        ),
        (
            RuntimeError("CUDA out of memory.\nTried to allocate 2 GiB"),
            "mira-scene align-demo: error: RuntimeError: CUDA out of memory.",
        ),
        (ValueError("bad checkpoint"), "mira-scene align-demo: error: bad checkpoint"),
    ],
)
def test_an_error_ends_with_one_line(monkeypatch, capsys, err, expected):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)
    monkeypatch.setattr(align_demo, "run", _raising(err))
    assert cli.main(ALIGN) == 1
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(expected), captured.err
    assert "Traceback" not in captured.err and "Tried to allocate" not in captured.err


def test_ctrl_c_exits_130_with_one_line(monkeypatch, capsys):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)
    monkeypatch.setattr(align_demo, "run", _raising(KeyboardInterrupt()))
    assert cli.main(ALIGN) == 130
    assert capsys.readouterr().err == "mira-scene: interrupted\n"


def test_an_import_error_while_registering_is_one_line_too(monkeypatch, capsys):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)

    def register(sub):
        raise ImportError("No module named 'torch'")

    monkeypatch.setattr(align_demo, "register", register)
    assert cli.main(ALIGN) == 1
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("err", [RuntimeError("boom"), KeyboardInterrupt()])
def test_the_traceback_env_lets_errors_through(monkeypatch, err):
    monkeypatch.setenv(cli.TRACEBACK_ENV, "1")
    monkeypatch.setattr(align_demo, "run", _raising(err))
    with pytest.raises(type(err)):
        cli.main(ALIGN)


def test_ctrl_c_from_a_real_process_is_status_130(tmp_path):
    code = (
        "import sys\n"
        "import mirascene.cli.app as cli\n"
        "from mirascene.cli import align_demo\n"
        "def run(args):\n    raise KeyboardInterrupt\n"
        "align_demo.run = run\n"
        "sys.exit(cli.main(['align-demo']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 130 and out.stderr == "mira-scene: interrupted\n"


def test_align_demo_json_holds_arguments_not_a_function(tmp_path, capsys):
    path = tmp_path / "demo.json"
    assert cli.main([*ALIGN, "--objects", "2", "--json", str(path)]) == 0
    text = path.read_text()
    assert "<function" not in text and " at 0x" not in text
    args = json.loads(text)["args"]
    assert "run" not in args
    assert args["trials"] == 1 and args["points"] == 50 and args["command"] == "align-demo"
