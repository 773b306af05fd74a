"""Issue #10's targets on today's main (before) and on this checkout (after),
measured in one run, alternating, in child processes."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tolerance" / "benchmarks"

# The 7-joint URDF arm of tests/e2e/test_general_chains.py at the PUMA
# example's sizes (10,000 robots forward, 200 calibrated, 1,000 validation poses).
ARM7 = """schema_version: 1
name: arm7
robot:
  kinematics: {convention: urdf, file: arm7.urdf, base: arm7_link0, tip: arm7_hand_tcp}
  tool: {xyz: [0, 0, 10], units: {length: mm}}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
spec: {accuracy: 0.5 mm, after_calibration: 0.1 mm}
analysis: {samples: 10000, seed: 3}
calibration:
  measurements: 40
  measure: pose
  noise: {position: 0.03 mm, orientation: 0.002 deg}
  instrument: {known: false, xyz: [1500, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  poses: {select: optimised, index: O1, candidates: 2000}
  validation_poses: 1000
  robots: 200
"""


def unpack(commit: str) -> Path:
    """The tree of `commit` in a folder of the user's cache (kept, so that its
    numba cache stays warm between benchmark runs)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", commit], capture_output=True,
                         text=True, check=True).stdout.strip()
    dest = CACHE / f"src-{sha[:12]}"
    if not (dest / "tolerance").is_dir():
        CACHE.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix="unpack-", dir=CACHE))
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", sha], capture_output=True,
                             check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
        shutil.rmtree(dest, ignore_errors=True)
        os.replace(tmp, dest)
    return dest


class Checkout:
    def __init__(self, label, root, cache=None):
        self.label, self.root = label, Path(root)
        cache = Path(cache) if cache else CACHE / f"cache-{label}"
        self.env = {**os.environ, "PYTHONPATH": str(self.root),
                    "NUMBA_CACHE_DIR": str(cache / "numba"),
                    "TOLERANCE_CACHE_DIR": str(cache / "kernels")}
        self.env.pop("CI", None)
        src = (self.root / "tolerance" / "cli" / "analyse.py").read_text()
        self.fwd_flag = ["--no-calibration"] if "no-calibration" in src else []

    def target(self, name, rep):
        out = subprocess.run([sys.executable, str(HERE / "targets.py"), name, str(rep)],
                             cwd=self.root, env=self.env, capture_output=True, text=True)
        if out.returncode:
            return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
        return json.loads(out.stdout.strip().splitlines()[-1])

    def cli(self, *args):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "tolerance.cli", *args], cwd=self.root,
                           env=self.env, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if r.returncode not in (0, 1):
            raise RuntimeError(f"{self.label}: tolerance {' '.join(args)} exited {r.returncode}: "
                               f"{r.stderr.strip()[-400:]}")
        return dt


def _fmt(v):
    return "—" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))


def cli_ratios(ck, design, repeats, studies=False):
    """Wall of analyse without and with the inverse mode (and calibrate with
    every study), min over repeats, alternating so that load hits both."""
    fwd, inv, cal = [], [], []
    for _ in range(repeats):
        fwd.append(ck.cli("analyse", str(design), "--quiet", *ck.fwd_flag))
        inv.append(ck.cli("analyse", str(design), "--quiet", "--calibration"))
        if studies:
            cal.append(ck.cli("calibrate", str(design), "--quiet"))
    return min(fwd), min(inv), (min(cal) if cal else None)


def targets_table(befores, *, quick=False, cold=False, cli=True, only=None):
    """befores: commits to compare with this checkout, comma-separated;
    only: names of targets.py rows to run (all when None), without the CLI runs."""
    work = Path(tempfile.mkdtemp(prefix="tolerance-bench-"))
    try:
        shutil.copy(ROOT / "tests" / "data" / "urdf" / "arm7.urdf", work / "arm7.urdf")
        (work / "arm7.yaml").write_text(ARM7)
        commits = [c for c in befores.split(",") if c]
        cks = [Checkout(c, unpack(c)) for c in commits] + [Checkout("after", ROOT)]
        print(f"\nissue #10 targets — {', '.join(commits)} and this checkout (after); one "
              f"run, alternating")
        rows = []
        designs = {"PUMA example": ROOT / "examples" / "puma560.yaml", "7-joint URDF arm": work / "arm7.yaml"}
        labels = [ck.label for ck in cks]
        res = {ck.label: {} for ck in cks}
        if cli:
            for ck in cks:          # warm the caches (compiling is timed in --cold only)
                for d in designs.values():
                    ck.cli("analyse", str(d), "--quiet", "--calibration")
                ck.cli("calibrate", str(designs["PUMA example"]), "--quiet")
            reps = 1 if quick else 2
            res = {ck.label: {} for ck in cks}
            for name, d in designs.items():
                for ck in cks:
                    res[ck.label][name] = cli_ratios(ck, d, reps, studies=name == "PUMA example")
            labels = [ck.label for ck in cks]
            for name in designs:
                rows.append((f"analyse, inverse mode / forward only — {name} (goal ≤ 2)",
                             *(f"{r[1] / r[0]:.2f} ({r[1]:.1f}/{r[0]:.1f} s)"
                               for r in (res[lab][name] for lab in labels))))
            rows.append(("calibrate with all studies / analyse forward only — PUMA (goal ≤ 3)",
                         *(f"{r[2] / r[0]:.2f} ({r[2]:.1f} s)"
                           for r in (res[lab]["PUMA example"] for lab in labels))))
        names = only or ("calibrated_robot", "sobol", "identify", "api", "mc")
        t = {ck.label: {} for ck in cks}
        for k in names:            # alternating checkouts row by row: load hits both
            for ck in cks:
                t[ck.label][k] = ck.target(k, 1 if quick else 3)
        get = lambda lab, k, f: t[lab][k].get(f)
        spec = [("one calibrated robot, first run [ms] (PUMA, 256 robots, 1,000 validation poses)",
                 "calibrated_robot", "first_ms_per_robot"),
                ("one calibrated robot, same robots again, bands ×1.5 [ms]", "calibrated_robot",
                 "again_ms_per_robot"),
                ("pose selection, 80 of 2,000, O1 [s] (nothing kept)", "calibrated_robot",
                 "pose_selection_s"),
                ("pose selection kept from an earlier run [s]", "calibrated_robot",
                 "pose_selection_kept_s"),
                ("Sobol D=42 N=1024 / forward MC of as many runs (goal ≤ 3)", "sobol", "ratio"),
                ("Pinocchio loop, PUMA [sample-poses/s] (api run)", "api", "pinocchio_per_s"),
                ("tool_position 20,000 × 100 [sample-poses/s]", "api", "tool_position_per_s"),
                ("tool_position 20,000 × 100, × Pinocchio loop (goal ≥ 100)", "api",
                 "tool_position_x_pinocchio"),
                ("tool_pose 20,000 × 100 [sample-poses/s]", "api", "tool_pose_per_s"),
                ("tool_pose 20,000 × 100, × Pinocchio loop (goal ≥ 100)", "api",
                 "tool_pose_x_pinocchio"),
                ("error_jacobian 2,000 × 100 [sample-poses/s]", "api", "error_jacobian_per_s"),
                ("error_jacobian 2,000 × 100, × Pinocchio loop (goal ≥ 100)", "api",
                 "error_jacobian_x_pinocchio"),
                ("error_jacobian, × Pinocchio's frame-Jacobian loop", "api",
                 "error_jacobian_x_pinocchio_jacobian"),
                ("error_jacobian's bound: writing its output once, × Pinocchio loop", "api",
                 "error_jacobian_write_bound_x_pinocchio"),
                ("one identification [ms] (goal: half of before)", "identify", "one_ms"),
                ("1,000 identifications [s] (goal: half of before)", "identify", "thousand_s"),
                ("Monte Carlo 1e5 × 100 end to end [sample-poses/s]", "mc", "per_s"),
                ("Monte Carlo 1e5 × 100 end to end, × Pinocchio loop (goal ≥ 800)", "mc",
                 "x_pinocchio")]
        for label, k, f in spec:
            if k in names:
                rows.append((label, *(_fmt(get(lab, k, f)) for lab in labels)))
        for ck in cks:
            for k, v in t[ck.label].items():
                if "error" in v:
                    print(f"  ({ck.label} {k}: {v['error']})")
        if cold:
            for ck in cks:
                for what, args in (("analyse", ["analyse", str(designs["PUMA example"]), "--quiet"] + ck.fwd_flag),
                                   ("analyse, inverse mode", ["analyse", str(designs["PUMA example"]), "--quiet", "--calibration"])):
                    fresh = Path(tempfile.mkdtemp(prefix="cold-", dir=work))
                    cold_ck = Checkout(ck.label, ck.root, cache=fresh)
                    c = cold_ck.cli(*args)
                    w = cold_ck.cli(*args)
                    res[ck.label][what] = (c, w)
            for what, goal in (("analyse", 15), ("analyse, inverse mode", 25)):
                rows.append((f"compile cost (cold − warm) of {what}, PUMA [s] (goal ≤ {goal})",
                             *(f"{res[lab][what][0] - res[lab][what][1]:.1f}" for lab in labels)))
        w = max(len(r[0]) for r in rows)
        print(f"{'target':<{w}}  " + "  ".join(f"{lab:>22}" for lab in labels))
        for r in rows:
            print(f"{r[0]:<{w}}  " + "  ".join(f"{v:>22}" for v in r[1:]))
        sys.stdout.flush()
    finally:
        shutil.rmtree(work, ignore_errors=True)
