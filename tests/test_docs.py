"""The docs' examples: every command line names options its command has, and the
Python examples not tested elsewhere run and give what the text says they give.

(docs/control.md, docs/physics.md and the "3D flight outputs" example of
docs/3d.md are run by tests/test_control.py, tests/test_order_cli.py and
tests/test_3d_flight_outputs.py.)
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer

from flocknav.cli import app

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(), flags=re.S | re.M)


def command_options() -> dict[str, set[str]]:
    group = typer.main.get_command(app)
    assert isinstance(group, typer.core.TyperGroup)
    return {
        name: {o for p in command.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}
        for name, command in group.commands.items()
    }


def command_lines() -> list[tuple[str, str, str]]:
    """(page, command, the rest of its line) for every ``flocknav CMD ...`` in the pages.

    A line continued with a backslash is joined to the next; a command ends at a
    backtick, ``&&``, ``|`` or ``#`` (a comment).
    """
    commands = command_options()
    found = []
    for page in PAGES:
        text = page.read_text().replace("\\\n", " ")
        for m in re.finditer(r"flocknav ([a-z0-9-]+)([^`\n]*)", text):
            if m.group(1) in commands:
                rest = re.split(r"&&|\||(?<!\S)#", m.group(2))[0]
                found.append((page.name, m.group(1), rest))
    return found


def test_every_command_line_in_the_docs_names_options_of_its_command():
    options = command_options()
    lines = command_lines()
    assert len(lines) > 60  # the scan finds the docs' commands (about 90 today)
    assert {command for _, command, _ in lines} == set(options)  # every command is shown
    unknown = [
        (page, command, option)
        for page, command, rest in lines
        for option in re.findall(r"(?<![\w-])--?[a-z][a-z0-9-]*", rest)
        if option not in options[command]
    ]
    assert unknown == []


def test_the_option_scan_catches_a_misspelt_option(monkeypatch, tmp_path):
    # The check above can fail: a page with a misspelt option is caught.
    page = tmp_path / "bad.md"
    page.write_text("```console\n$ flocknav navigate --p-los 0.3 --trials 2\n```\n")
    monkeypatch.setattr(sys.modules[__name__], "PAGES", [page])
    options = command_options()
    ((_, command, rest),) = command_lines()
    assert [o for o in re.findall(r"(?<![\w-])--?[a-z][a-z0-9-]*", rest)] == [
        "--p-los",
        "--trials",
    ]
    assert "--p-los" not in options[command] and "--trials" in options[command]


def run_page(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *skip: str) -> dict:
    """Run a docs page's Python blocks in order in one namespace, in ``tmp_path``."""
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, Any] = {}
    blocks = [b for b in python_blocks(ROOT / "docs" / name) if not any(s in b for s in skip)]
    assert blocks, name
    for block in blocks:
        exec(compile(block, f"docs/{name}", "exec"), namespace)
    return namespace


def test_model_md_hop_hierarchy_example(tmp_path, monkeypatch):
    ns = run_page("model.md", tmp_path, monkeypatch)
    assert ns["params"].hops == 3 and ns["params"].hop_weights == (20, 10, 5, 1)
    result = ns["result"]
    assert result.converged and 0 <= result.k_con <= result.steps


def test_realworld_md_examples(tmp_path, monkeypatch):
    ns = run_page("realworld.md", tmp_path, monkeypatch)
    r = ns["r"]  # the 3D flight with every condition (the last example to define r)
    assert r.final.velocities.shape == (15, 3)  # as the comment says: (15, 3), 1, ...
    assert r.failed == 1 and r.messages_lost > 0
    assert np.isfinite(r.series.cohesion[-1]) and 0 < r.series.connectivity[-1] <= 1
    lam2 = ns["lam2"]  # one a snapshot of the 2D lap recorded every 50 steps
    assert lam2.ndim == 1 and np.all(lam2 >= -1e-9)


def test_3d_md_examples(tmp_path, monkeypatch):
    ns = run_page("3d.md", tmp_path, monkeypatch, "Trajectory.from_flights")
    one = ns["one"]
    assert one.final.positions.shape == (201, 3) and one.final.headings.shape == (201, 3)
    np.testing.assert_allclose(np.linalg.norm(one.final.headings, axis=1), 1.0, atol=1e-12)
    assert one.recording.positions.shape[1:] == (201, 3)
    on = ns["on"]
    assert on.positions.shape == (15, 3) and on.headings.shape == (15, 3)
    # "the informed drone at the top": the helix ends at altitude 1 + 2 = 3.
    top = ns["path"].points[-1]
    top_z = ns["run_flight"](ns["params"], ns["spiral"], seed=0).positions[0][2]
    assert top[2] == pytest.approx(3.0) and abs(top_z - top[2]) < 0.5


def test_viewer_md_example(tmp_path, monkeypatch):
    # The page's first command records r.nc; its Python example then reads it.
    monkeypatch.chdir(tmp_path)
    subprocess.run(
        [sys.executable, "-m", "flocknav", "align", "--trials", "1", "--record", "r.nc"],
        check=True,
        capture_output=True,
    )
    ns = run_page("viewer.md", tmp_path, monkeypatch)
    page = ns["page"]
    assert page.drones == 201 and 0 < page.frames <= 500
    assert (tmp_path / "r.html").stat().st_size == page.size


def test_tune_md_example(tmp_path, monkeypatch):
    # The example as written, with the time budget cut from 60 s to a few.
    (code,) = python_blocks(ROOT / "docs" / "tune.md")
    assert "budget=60" in code
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, Any] = {}
    exec(compile(code.replace("budget=60", "budget=3"), "docs/tune.md", "exec"), namespace)
    r = namespace["r"]
    assert set(r.best) == {"k_alpha", "k_beta"}
    assert r.default == {"k_alpha": 10.0, "k_beta": 5.0}
    assert len(namespace["table"]) >= 1 and (tmp_path / "tune.db").exists()


def test_3d_md_picture_scripts_run_and_say_true(tmp_path, monkeypatch):
    # The two scripts that made docs/3d-snapshot.png and docs/3d-flight.png, run in a
    # scratch folder with its own docs/ (the repository's pictures are left alone).
    scripts = re.findall(r"python - <<'EOF'\n(.*?)^EOF", (ROOT / "docs" / "3d.md").read_text(),
                         flags=re.S | re.M)  # fmt: skip
    assert len(scripts) == 2
    (tmp_path / "docs").mkdir()
    monkeypatch.chdir(tmp_path)
    snapshot: dict[str, Any] = {}
    exec(compile(scripts[0], "docs/3d.md", "exec"), snapshot)
    assert "k_con = 125" in scripts[0]
    assert snapshot["fn"].run_trial(snapshot["params"], seed=0).k_con == 125
    flight: dict[str, Any] = {}
    exec(compile(scripts[1], "docs/3d.md", "exec"), flight)
    assert "all 14 follow" in scripts[1] and flight["result"].followers == 14
    for name in ("3d-snapshot.png", "3d-flight.png"):
        assert (tmp_path / "docs" / name).stat().st_size > 20_000, name


def test_benchmark_commands_name_options_their_scripts_have():
    # benchmarks/README.md's commands are not run here (they time the machine): their
    # options must be the scripts' own.
    lines = re.findall(r"benchmarks/(bench_\w+\.py)([^`\n#]*)",
                       (ROOT / "benchmarks" / "README.md").read_text())  # fmt: skip
    scripts = {script for script, _ in lines}
    # Every benchmark script is documented there, and only those.
    assert scripts == {p.name for p in (ROOT / "benchmarks").glob("bench_*.py")}
    helps = {
        script: subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--help"],
                               capture_output=True, text=True, check=True).stdout
        for script in scripts
    }  # fmt: skip
    unknown = [(script, option) for script, rest in lines
               for option in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", rest)
               if option not in helps[script]]  # fmt: skip
    assert unknown == []
    assert sum(len(re.findall(r"--[a-z]", rest)) for _, rest in lines) >= 8  # the scan sees them
