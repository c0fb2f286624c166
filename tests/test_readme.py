"""The README is the front door: its examples must run as written."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.S)


def flocknav_commands() -> list[str]:
    commands = []
    for block in blocks("bash"):
        for line in block.splitlines():
            for part in line.split("&&"):
                if part.strip().startswith("flocknav "):
                    commands.append(part.strip())
    return commands


def test_readme_has_the_two_quick_start_commands_and_ci_runs_the_test_one():
    bash = [line for block in blocks("bash") for line in block.splitlines()]
    install_and_run = [line for line in bash if "pip install" in line and "flocknav align" in line]
    test = [line for line in bash if 'pip install -e ".[test]"' in line and "pytest" in line]
    assert len(install_and_run) == 1 and len(test) == 1
    assert test[0] in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize("code", blocks("python"))
def test_python_examples_run(code):
    exec(compile(code, "README.md", "exec"), {})


def test_command_examples_run_in_order(tmp_path):
    # In one scratch folder, in README order: later commands read what earlier ones wrote.
    expected = {
        "align": "converged",
        "navigate": "followers",
        "avoid": "Dis (eq. 24)",
        "animate": "frames of trial 0",
    }
    commands = flocknav_commands()
    assert len(commands) >= 8
    for command in commands:
        args = shlex.split(command)[1:]
        done = subprocess.run([sys.executable, "-m", "flocknav", *args], capture_output=True,
                              text=True, check=False, cwd=tmp_path)  # fmt: skip
        assert done.returncode == 0, (command, done.stderr)
        if "--json" not in args:
            assert expected[args[0]] in done.stdout, command
        if args[:3] == ["align", "--model", "wvem"] and "--trials" in args:
            assert "converged        100/100" in done.stdout
    assert (tmp_path / "runs" / "align.gif").stat().st_size > 10_000
