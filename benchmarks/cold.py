"""Cold start on the installed package: the compile cost (cold − warm, in one
run) of each command, before (commits) and after (this checkout).

    python -m benchmarks.cold [--before main] [--after COMMIT]
                              [--commands analyse,inverse,calibrate,sequence]

Each tree is installed (``pip install --target``, no dependencies: those of
this Python) into a temporary folder and run from another one, so neither
the checkout nor its numba cache is on the path. Cold = an empty
``NUMBA_CACHE_DIR`` and an empty ``TOLERANCE_CACHE_DIR``; warm = the same
command again on the cache the cold run left. "New joint sequence": a 7-joint
arm, after the PUMA commands have filled the cache (only what is specific to
the chain compiles). Wall and CPU seconds of the child (CPU is steadier on a
shared machine). Writes nothing into the tracked tree.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
GOALS = {"analyse": 15, "inverse": 25, "calibrate": 30, "sequence": 8}   # [s] of compiling
LABELS = {"analyse": "analyse --no-calibration, PUMA", "inverse": "analyse (inverse mode), PUMA",
          "calibrate": "calibrate (all studies), PUMA",
          "sequence": "analyse, new joint sequence (7-joint URDF arm)"}


def _tree(commit: str | None, dest: Path) -> Path:
    """The source of `commit` (None: this checkout as it is, without .git)."""
    src = dest / "src"
    if commit is None:
        shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
            ".git", "__pycache__", "*.egg-info", "build", "dist", ".pytest_cache"))
    else:
        src.mkdir(parents=True)
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", commit], capture_output=True,
                             check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=tar, check=True)
    return src


def install(commit: str | None, dest: Path) -> Path:
    """Install the tree into dest/site; its path."""
    src = _tree(commit, dest)
    site = dest / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                    "--no-build-isolation", "--target", str(site), str(src)],
                   check=True, cwd=dest, capture_output=True)
    shutil.rmtree(src)
    return site


def run(site: Path, cache: Path, cwd: Path, args) -> tuple:
    """(wall, cpu) seconds of `python -m tolerance.cli *args` in a child."""
    env = {**os.environ, "PYTHONPATH": str(site), "NUMBA_CACHE_DIR": str(cache / "numba"),
           "TOLERANCE_CACHE_DIR": str(cache / "tolerance")}
    env.pop("CI", None)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "tolerance.cli", *args], cwd=cwd, env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode not in (0, 1):
        raise RuntimeError(f"tolerance {' '.join(args)} exited {r.returncode}: "
                           f"{r.stderr.strip()[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def commands(work: Path, flag_no_cal: list) -> dict:
    from benchmarks.compare import ARM7
    shutil.copy(ROOT / "tests" / "data" / "urdf" / "arm7.urdf", work / "arm7.urdf")
    (work / "arm7.yaml").write_text(ARM7)
    puma = str(ROOT / "examples" / "puma560.yaml")
    return {"analyse": ["analyse", puma, "--quiet", *flag_no_cal],
            "inverse": ["analyse", puma, "--quiet", "--calibration"],
            "calibrate": ["calibrate", puma, "--quiet"],
            "sequence": ["analyse", str(work / "arm7.yaml"), "--quiet", "--calibration"]}


def cold_warm(site: Path, work: Path, which) -> dict:
    """(cold − warm) wall and CPU of each command, each from empty caches but
    "sequence", which starts from the caches the PUMA's inverse mode left."""
    src = next(site.glob("tolerance/cli/analyse.py")).read_text()
    cmds = commands(work, ["--no-calibration"] if "no-calibration" in src else [])
    out = {}
    warm_puma = None
    for name in which:
        cache = Path(tempfile.mkdtemp(prefix=f"cache-{name}-", dir=work))
        if name == "sequence":
            if warm_puma is None:
                warm_puma = Path(tempfile.mkdtemp(prefix="cache-puma-", dir=work))
                run(site, warm_puma, work, cmds["inverse"])
            shutil.rmtree(cache)
            shutil.copytree(warm_puma, cache)
        cold = run(site, cache, work, cmds[name])
        warm = run(site, cache, work, cmds[name])
        out[name] = (cold, warm)
        if name == "inverse" and warm_puma is None:
            warm_puma = cache
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cold")
    ap.add_argument("--before", default="main", help="commits to measure as before, "
                    "comma-separated ('' for none)")
    ap.add_argument("--after", default=None, help="a commit to measure as after (default: this "
                    "checkout as it is)")
    ap.add_argument("--commands", default=",".join(GOALS))
    args = ap.parse_args(argv)
    which = [c for c in args.commands.split(",") if c]
    work = Path(tempfile.mkdtemp(prefix="tolerance-cold-"))
    try:
        trees = [(c, c) for c in args.before.split(",") if c] + [(args.after or "after",
                                                                   args.after)]
        res = {}
        for label, commit in trees:
            site = install(commit, work / f"install-{label}")
            res[label] = cold_warm(site, work, which)
        print(f"\ncompile cost = cold − warm on the installed package, one run, "
              f"{os.cpu_count()} cores [s wall / s CPU]")
        w = max(len(v) for v in LABELS.values()) + 12
        print(f"{'command (goal)':<{w}}" + "".join(f"{lab:>30}" for lab, _ in trees))
        for name in which:
            cells = []
            for lab, _ in trees:
                (cw, cc), (ww, wc) = res[lab][name]
                cells.append(f"{cw - ww:5.1f} / {cc - wc:5.1f} (warm {ww:4.1f})")
            print(f"{LABELS[name] + f' (≤ {GOALS[name]})':<{w}}" + "".join(f"{c:>30}" for c in cells))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
