"""The sample CI workflow in examples/pipeline runs: every option it passes
exists, and its `tolerance check` command, run as written on a copy of the
examples (with a small population), writes what the later steps read."""
from __future__ import annotations

import shlex
import shutil
from pathlib import Path

import typer.main
import yaml
from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[2]
WORKFLOW = ROOT / "examples" / "pipeline" / "design-review.yml"


def _tolerance_commands():
    flow = yaml.safe_load(WORKFLOW.read_text(encoding="utf-8"))
    for job in flow["jobs"].values():
        for step in job["steps"]:
            run = step.get("run", "")
            if run.strip().startswith("tolerance "):
                yield shlex.split(run)[1:]


def test_every_option_of_the_workflow_exists():
    commands = list(_tolerance_commands())
    assert commands, "the workflow runs no tolerance command"
    cli = typer.main.get_command(app)
    for argv in commands:
        sub = cli.commands[argv[0]]
        known = {o for p in sub.params for o in p.opts + p.secondary_opts}
        flags = [a for a in argv[1:] if a.startswith("--")]
        unknown = [f for f in flags if f.split("=")[0] not in known]
        assert not unknown, f"{argv[0]}: options the CLI does not have: {unknown}"


def test_the_check_step_runs_as_written(tmp_path, monkeypatch):
    designs = tmp_path / "designs"
    designs.mkdir()
    for name in ("ur5.yaml", "arm6_urdf.yaml", "arm6.urdf"):
        shutil.copy(ROOT / "examples" / name, designs / name)
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    small = ["--samples", "200"]
    made = runner.invoke(app, ["check", "designs/ur5.yaml", "designs/arm6_urdf.yaml",
                               "--json", "designs/baseline.json", "--quiet", *small])
    assert made.exit_code in (0, 1), made.output
    (argv,) = [a for a in _tolerance_commands() if a[0] == "check"]
    # the shell expands the glob; the workflow's own options, plus a small population
    args = [a for a in argv if a != "designs/*.yaml"]
    args[1:1] = sorted(str(p.relative_to(tmp_path)) for p in designs.glob("*.yaml"))
    res = runner.invoke(app, args + small)
    # same designs, same seed: the baseline's figures again, so no regression
    assert res.exit_code == made.exit_code, res.output
    for out in ("out/check.json", "out/check.xml", "out/summary.md"):
        assert (tmp_path / out).stat().st_size > 0, out
