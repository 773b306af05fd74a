"""What every command shares: --version, help text, outputs written all or
none (with real write failures), and interrupts as exit codes 130 / 143."""
import errno
import json
import os
import resource
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.cli import common

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def cli(*args, **kw):
    """The CLI in a child process of this worktree's code."""
    return subprocess.Popen([sys.executable, "-m", "tolerance.cli", *map(str, args)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def test_version_is_the_projects():
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    r = run("--version")
    assert r.exit_code == 0 and r.output.strip() == f"tolerance {version}"


def _commands():
    group = typer.main.get_command(app)
    return group, group.commands


def test_help_text_on_every_option_no_bool_metavar_no_literal_percent():
    group, commands = _commands()
    for name, cmd in commands.items():
        for p in cmd.params:
            if p.param_type_name == "option" and p.name != "help":
                assert p.help, f"{name} {p.opts} has no help text"
        r = run(name, "--help")
        assert r.exit_code == 0
        assert "<bool>" not in r.output and "%%" not in r.output, name
    assert "<bool>" not in run("--help").output


def test_command_list_is_one_sentence_per_command():
    _, commands = _commands()
    for name, cmd in commands.items():
        first = cmd.help.strip().split("\n\n")[0]
        assert "\n" not in first and first[-1] in ".?", (name, first)
    listing = run("--help").output
    for name, cmd in commands.items():
        assert cmd.help.split("\n\n")[0].split()[0] in listing


def test_seed_beyond_the_generators_range_is_a_usage_error(tmp_path):
    out = tmp_path / "r.json"
    for cmd in ("analyse", "calibrate"):
        r = run(cmd, EXAMPLES / "puma560.yaml", "--seed", 2 ** 62, "--json", out)
        assert r.exit_code == 2 and "--seed" in r.output, r.output
    assert not out.exists()
    from tolerance.schema import MAX_SEED
    assert common.MAX_SEED == MAX_SEED == 2 ** 62 - 1


# ---------------------------------------------------------------- outputs
def test_folder_in_the_way_refused_before_any_work(tmp_path):
    (tmp_path / "r.json").mkdir()
    t0 = time.perf_counter()
    r = run("analyse", EXAMPLES / "puma560.yaml", "--json", tmp_path / "r.json", "--quiet")
    assert r.exit_code == 2
    assert f"cannot write {tmp_path / 'r.json'}: is a folder" in r.output
    assert "Traceback" not in r.output
    assert time.perf_counter() - t0 < 30        # refused up front, not after the run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_html_path_a_folder_leaves_no_json_behind(tmp_path):
    (tmp_path / "report.html").mkdir()
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 200, "--json",
            tmp_path / "r.json", "--html", tmp_path / "report.html", "--quiet")
    assert r.exit_code == 2 and "cannot write" in r.output and "report.html" in r.output
    assert not (tmp_path / "r.json").exists()


def test_parent_that_is_a_file(tmp_path):
    (tmp_path / "afile").write_text("x")
    r = run("init", tmp_path / "afile" / "design.yaml")
    assert r.exit_code == 2 and "cannot write" in r.output and "is a file" in r.output
    assert (tmp_path / "afile").read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = run("init", ro / "design.yaml")
        assert r.exit_code == 2 and f"cannot write {ro / 'design.yaml'}" in r.output
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_file_size_limit_of_the_process_a_real_failing_write(tmp_path):
    """RLIMIT_FSIZE makes the kernel refuse the write itself (EFBIG), as a full
    disk would refuse it (ENOSPC): exit 2, the message, and no file at all."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))
    target = tmp_path / "design.yaml"
    p = cli("init", target, preexec_fn=limit)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 2, stderr
    assert f"cannot write {target}: file too large" in stderr
    assert list(tmp_path.iterdir()) == []


def test_full_disk_on_the_second_output_keeps_all_or_none(tmp_path, monkeypatch):
    """The second file's write fails (ENOSPC injected at its fsync): the first
    file's temporary goes too, and files already there keep their content."""
    a, b = tmp_path / "a.json", tmp_path / "b.html"
    a.write_text("old a")
    calls = []
    real_fsync = os.fsync

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)
    monkeypatch.setattr(common.os, "fsync", fsync)
    with pytest.raises(common.OutputError, match=r"cannot write .*b\.html: no space left"):
        common.write_outputs({a: "new a", b: "new b"})
    assert a.read_text() == "old a" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_outputs_are_renamed_with_signals_blocked(tmp_path, monkeypatch):
    """A SIGINT that arrives between two renames is held back until both are
    done: the set is complete, then the interrupt is raised."""
    seen = []
    real_replace = os.replace

    def replace(src, dst):
        real_replace(src, dst)
        if not seen:
            os.kill(os.getpid(), signal.SIGINT)
        seen.append(Path(dst).name)
    monkeypatch.setattr(common.os, "replace", replace)
    old = signal.signal(signal.SIGINT, common._raise_interrupted)
    try:
        with pytest.raises(common.Interrupted):
            common.write_outputs({tmp_path / "a.json": "a", tmp_path / "b.xml": "b"})
    finally:
        signal.signal(signal.SIGINT, old)
    assert seen == ["a.json", "b.xml"]
    assert (tmp_path / "a.json").read_text() == "a" and (tmp_path / "b.xml").read_text() == "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.xml"]


# ---------------------------------------------------------------- interrupts
def _cpu_seconds(pid) -> float:
    """CPU time a process has used (Linux /proc; +inf elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("inf")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _interrupt(args, sig, tmp_path, after=3.0, computing=6.0):
    """Signal the run once it computes: `after` seconds and `computing` s of
    CPU (importing the numerics takes ~3 s of CPU; on a loaded machine a
    fixed delay would land in the imports, before the handlers exist)."""
    p = cli(*args)
    time.sleep(after)
    deadline = time.monotonic() + 180
    while p.poll() is None and _cpu_seconds(p.pid) < computing and time.monotonic() < deadline:
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()
    p.send_signal(sig)
    _, stderr = p.communicate(timeout=60)
    leftovers = sorted(x.name for x in tmp_path.iterdir() if x.name != "d.yaml")
    return p.returncode, stderr, leftovers


def test_long_analyse_terminated(tmp_path):
    """(SIGINT in a long forward run, at a known chunk: tests/e2e/test_interrupts.py)"""
    rc, stderr, left = _interrupt(
        ["analyse", EXAMPLES / "puma560.yaml", "--samples", 3_000_000, "--json",
         tmp_path / "r.json", "--html", tmp_path / "r.html", "--quiet"], signal.SIGTERM, tmp_path)
    assert rc == 143, stderr
    assert "Aborted" not in stderr and "Traceback" not in stderr
    assert left == []


def test_check_run_terminated(tmp_path):
    d = tmp_path / "d.yaml"
    d.write_text((EXAMPLES / "ur5.yaml").read_text())
    rc, stderr, left = _interrupt(["check", d, d, d, "--samples", 3_000_000, "--json",
                                   tmp_path / "c.json", "--junit", tmp_path / "c.xml",
                                   "--quiet"], signal.SIGTERM, tmp_path)
    assert rc == 143, stderr
    assert left == []


def test_interrupt_outside_the_command_body(tmp_path):
    """SIGINT while the arguments are parsed (an interactive prompt stands
    for any moment outside the body): 130, not Typer's 'Aborted!' and 1."""
    code = ("import typer, time\n"
            "from tolerance.cli import common\n"
            "@common.app.command('wait-here')\n"
            "def _w(x: str = typer.Option(..., prompt=True)): pass\n"
            "common.main()\n")
    p = subprocess.Popen([sys.executable, "-c", code, "wait-here"], cwd=ROOT, text=True,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(3)
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=30)
    assert p.returncode == 130, stderr
    assert "Aborted" not in stderr


def test_keyboard_interrupt_in_a_command_is_130_in_process(tmp_path, monkeypatch):
    """Without the console script's handlers (a library caller, this test
    process), Ctrl-C arrives as KeyboardInterrupt: still 130."""
    import tolerance.schema

    def stop(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(tolerance.schema, "load_design", stop)
    r = run("validate", EXAMPLES / "puma560.yaml")
    assert r.exit_code == 130 and "interrupted" in r.output
