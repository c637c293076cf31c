"""The `ontime` entry point: help and version work from an installed package."""

import os
import subprocess
import sys

import pytest

from cli import main as cli


def test_version_names_the_package(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("ontime ")
    assert out.split()[1][0].isdigit()


def test_console_script_help_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "cli.main", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "usage: ontime" in done.stdout


def test_serve_refuses_a_public_host_without_a_token() -> None:
    env = {k: v for k, v in os.environ.items() if k != "ONTIME_TOKEN"}
    done = subprocess.run(
        [sys.executable, "-m", "cli.main", "serve", "--host", "0.0.0.0", "--no-dashboard"],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        timeout=60,
    )
    assert done.returncode == 2
    assert "ONTIME_TOKEN" in done.stderr and "0.0.0.0" in done.stderr


def test_openapi_command_prints_the_schema() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "cli.main", "openapi"], capture_output=True, text=True, check=True
    )
    assert done.stdout.startswith("openapi: 3.")
