"""Simulated measurements of ONE robot built to examples/puma560.yaml, for
`tolerance calibrate --measurements` (writes the same measurements in both
layouts the reader accepts, and a held-out set):

    puma560_robot_figaroh.csv    FIGAROH's layout: x1,y1,z1 [m], J1…J6 [rad]
    puma560_robot_eol.csv        the end-of-line layout: robot,J1_deg…,x_mm…
    puma560_robot_heldout.csv    other configurations over the workspace (FIGAROH)

The robot: errors drawn from the design's tolerances (seed 2025, not the
design's), its own masses, drive compliance under gravity, encoder
quantisation and the laser tracker's noise, measured at the design's
calibration configurations. Its true errors are written beside the files
(`--truth`, .npz) for a round-trip check.

    python examples/make_robot_measurements.py [--seed 2025] [--out DIR]
"""
import argparse
import csv
from pathlib import Path

import numpy as np

import tolerance
from calibration.simulate import simulate_measurements
from calibration.studies import Simulator
from tolerance.sampling import Stream, block_rng, workspace_poses

HERE = Path(__file__).resolve().parent


def simulate_robot(design, seed, held_out=60):
    """(q, measured positions) at the calibration configurations, the same
    for `held_out` random workspace configurations, and the truth."""
    sim = Simulator(design, seed=seed)
    q = sim.measurement_poses(sim.base_case())
    delta, cm = sim.robot(0)
    cal = design.calibration
    q_v = workspace_poses(design.workspace.limits, held_out, "random", seed=seed + 1)
    out = []
    for k, qq in enumerate((q, q_v)):
        meas = simulate_measurements(design.model, delta, qq, encoder_resolution=sim.resolution,
                                     compliance=cm, noise_position=cal.noise_position,
                                     T_instrument_base=cal.T_instrument_base,
                                     rng=block_rng(seed, Stream.NOISE, k))
        out.append((meas.q_read, meas.positions))
    return out[0], out[1], (delta, cm)


def write_figaroh(path, model, q, p):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "y1", "z1"] + list(model.joint_names))
        for qk, pk in zip(q, p):
            w.writerow([repr(float(v)) for v in pk] + [repr(float(v)) for v in qk])


def write_end_of_line(path, model, q, p, robot="SN2025"):
    unit = ["mm" if pr else "deg" for pr in model.prismatic]
    scale = np.where(model.prismatic, 1e3, 180 / np.pi)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["robot"] + [f"{j}_{u}" for j, u in zip(model.joint_names, unit)]
                   + ["x_mm", "y_mm", "z_mm"])
        for qk, pk in zip(q, p):
            w.writerow([robot] + [repr(float(v)) for v in qk * scale]
                       + [repr(float(v)) for v in pk * 1e3])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=2025)
    ap.add_argument("--out", type=Path, default=HERE)
    ap.add_argument("--truth", action="store_true", help="also write the true errors (.npz)")
    args = ap.parse_args(argv)
    d = tolerance.load_design(HERE / "puma560.yaml")
    (q, p), (q_v, p_v), (delta, _) = simulate_robot(d, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    write_figaroh(args.out / "puma560_robot_figaroh.csv", d.model, q, p)
    write_end_of_line(args.out / "puma560_robot_eol.csv", d.model, q, p)
    write_figaroh(args.out / "puma560_robot_heldout.csv", d.model, q_v, p_v)
    if args.truth:
        np.savez(args.out / "puma560_robot_truth.npz", delta=delta)
    print(f"wrote {args.out}: {len(q)} configurations in two layouts, {len(q_v)} held out")


if __name__ == "__main__":
    main()
