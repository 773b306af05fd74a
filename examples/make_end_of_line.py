"""Simulated end-of-line measurements of PUMA-560-class robots built to
examples/puma560.yaml, for `tolerance asbuilt` (writes puma560_end_of_line.csv).

Each robot: errors drawn from the design's tolerances (seed 2024, not the
design's), its own masses, drive compliance under gravity, encoder
quantisation, and the laser tracker's noise, measured at the design's
calibration configurations. `--widen NAME FACTOR` builds one tolerance wider
than the drawing says (to see the check catch it).

    python examples/make_end_of_line.py [--robots 30] [--widen link2.da 2.5] [--out file.csv]
"""
import argparse
import csv
from pathlib import Path

import numpy as np

import tolerance
from calibration.simulate import simulate_measurements
from calibration.studies import Simulator
from tolerance.sampling import Stream, block_rng, draw_inputs

HERE = Path(__file__).resolve().parent


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--widen", nargs=2, metavar=("INPUT", "FACTOR"))
    ap.add_argument("--out", type=Path, default=HERE / "puma560_end_of_line.csv")
    args = ap.parse_args(argv)
    d = tolerance.load_design(HERE / "puma560.yaml")
    sim = Simulator(d, seed=args.seed)
    q = sim.measurement_poses(sim.base_case())
    tol, cal, m = d.tolerances, d.calibration, d.model
    x = draw_inputs(tol, seed=args.seed, start=0, stop=args.robots)
    if args.widen:
        x[:, tol.names.index(args.widen[0])] *= float(args.widen[1])
    deltas = tol.to_deltas(x)
    unit = ["mm" if p else "deg" for p in m.prismatic]
    scale = np.where(m.prismatic, 1e3, 180 / np.pi)
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["robot"] + [f"{j}_{u}" for j, u in zip(m.joint_names, unit)]
                   + ["x_mm", "y_mm", "z_mm"])
        for r in range(args.robots):
            _, cm = sim.robot(r)
            meas = simulate_measurements(m, deltas[r], q, encoder_resolution=sim.resolution,
                                         compliance=cm, noise_position=cal.noise_position,
                                         T_instrument_base=cal.T_instrument_base,
                                         rng=block_rng(args.seed, Stream.NOISE, r))
            for qk, pk in zip(q, meas.positions):
                w.writerow([f"SN{1000 + r}"] + [f"{v:.6f}" for v in qk * scale]
                           + [f"{v:.4f}" for v in pk * 1e3])
    print(f"wrote {args.out}: {args.robots} robots × {len(q)} configurations")


if __name__ == "__main__":
    main()
