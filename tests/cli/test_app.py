"""The mira-scene command: help, the demo, its JSON and bad arguments."""

import json
import subprocess
import sys

import pytest

from mirascene.cli.app import build_parser, config_from_args, main
from mirascene.config import field_docs
from mirascene.geometry.config import AlignConfig


def test_help_runs_as_a_console_command():
    out = subprocess.run(
        [sys.executable, "-m", "mirascene.cli", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "demo" in out.stdout


def test_every_config_field_is_an_option_with_its_docstring():
    text = build_parser()._subparsers._group_actions[0].choices["align-demo"].format_help()
    for name, doc in field_docs(AlignConfig).items():
        assert "--" + name.replace("_", "-") in text
        assert doc, f"AlignConfig.{name} has no docstring"


def test_options_override_the_preset():
    args = build_parser().parse_args(["align-demo", "--alpha", "0.05", "--max-iterations", "77"])
    cfg = config_from_args(AlignConfig(), args)
    assert cfg.alpha == 0.05 and cfg.max_iterations == 77 and cfg.sample_size == 6


def test_demo_prints_tables_and_writes_json(tmp_path, capsys):
    out = tmp_path / "demo.json"
    assert main(["align-demo", "--trials", "2", "--points", "400", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for method in ("umeyama", "ransac", "irls", "joint shared-up (incl. RANSAC init)"):
        assert method in text
    data = json.loads(out.read_text())
    methods = [r["method"] for r in data["single_object"]]
    assert methods == ["umeyama", "ransac", "irls"]
    assert all(0.0 <= r["mean_box_iou"] <= 1.0 for r in data["single_object"])


@pytest.mark.parametrize(
    "bad",
    [
        ["align-demo", "--outliers", "1.5"],
        ["align-demo", "--noise", "loud"],
        ["align-demo", "--trials", "0"],
        ["nonsense"],
    ],
)
def test_bad_arguments_exit_non_zero(bad):
    with pytest.raises(SystemExit) as exc:
        main(bad)
    assert exc.value.code != 0
