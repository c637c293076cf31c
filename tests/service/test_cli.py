"""The `ontime` entry point: help and version work from an installed package."""

import subprocess
import sys

import pytest

from service import cli


def test_version_names_the_package(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("ontime ")
    assert out.split()[1][0].isdigit()


def test_console_script_help_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "service.cli", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "usage: ontime" in done.stdout
