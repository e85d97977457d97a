"""Global CLI options: --version, -q, --log-level."""

from __future__ import annotations

import logging

import pytest

from recovery.cli import build_parser, main


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("ugv-recovery ")


@pytest.mark.parametrize(("argv", "level"), [([], logging.INFO), (["-q"], logging.WARNING),
                                             (["-v"], logging.DEBUG),
                                             (["-v", "--log-level", "error"], logging.ERROR)])
def test_log_level(monkeypatch, argv, level):
    seen = {}
    monkeypatch.setattr(logging, "basicConfig", lambda **kw: seen.update(kw))
    assert main([*argv, "config", "--check", "/nonexistent.toml"]) == 1
    assert seen["level"] == level


def test_camera_is_a_subcommand():
    args = build_parser().parse_args(["camera", "import", "calib.yaml", "--width", "640"])
    assert args.file.name == "calib.yaml" and args.width == 640
