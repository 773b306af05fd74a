"""Forward accuracy with the design's drives: compliance, bearing tilt, encoders."""
from pathlib import Path

import numpy as np
import pytest

import tolerance
from tolerance.analysis import design_poses
from tolerance.drives import compliance_model, forward_effects
from calibration.simulate import true_positions
from tolerance.kernelgen import quantisation_errors
from tolerance.propagate import propagate
from tolerance.sampling import draw_inputs

ROOT = Path(__file__).resolve().parents[2]
DESIGN = tolerance.load_design(ROOT / "examples/puma560.yaml")


def test_forward_errors_equal_the_calibration_simulators_true_robot():
    # Independent route: calibration.simulate.true_positions deflects the robot
    # with Pinocchio at the quantised pose and applies the tilt itself.
    model, tol = DESIGN.model, DESIGN.tolerances
    q = design_poses(DESIGN, 1)[:24]
    eff = forward_effects(DESIGN, q, seed=1)
    assert eff.tilt is not None and eff.quantised_joints == (0, 1, 2)
    r = propagate(model, tol, q, samples=5, seed=1, metric="max", accuracy=1e-3, effects=eff)
    cm = compliance_model(DESIGN)
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=5))
    e = quantisation_errors(eff.key, np.arange(5), q.shape[0], model.n_joints, eff.resolution)
    for i in range(5):
        p = true_positions(model, d[i], q, compliance=cm, encoder_errors=e[i])
        err = np.linalg.norm(p - model.tool_position(q), axis=-1).max()
        # the forward mode deflects at the commanded pose: differs by ~1e-9 m
        assert abs(r.metric_per_robot[i] - err) < 2e-8


def test_compliance_offset_and_quantisation_in_the_analytic_block():
    from tolerance.tolerances import ToleranceInput, ToleranceSet
    model = DESIGN.model
    q = design_poses(DESIGN, 2)[:12]
    eff = forward_effects(DESIGN, q, seed=2)
    tiny = ToleranceSet(tuple(ToleranceInput(p, "length", "normal", -1e-6, 1e-6,
                                             coefficients={p: 1.0})
                              for p in model.param_names if p.endswith((".da", ".dc"))),
                        tuple(model.param_names))
    r = propagate(model, tiny, q, samples=20000, seed=3, accuracy=1.0, effects=eff)
    an = r.analytic
    z = (r.pose_map.mean_error - an.mean) / np.sqrt(np.diagonal(an.cov, axis1=-2, axis2=-1) / 20000)
    assert np.all(np.abs(z) < 4.5), z        # 36 components, N(0,1) each
    assert np.max(np.linalg.norm(an.mean, axis=-1)) > 1e-4       # the sag is there
    zz = (r.pose_map.mean_square - an.mean_square) / r.pose_map.mean_square_se
    assert np.all(np.abs(zz) < 4.5), zz


def test_geometry_only_switch(tmp_path):
    a = tolerance.analyse(DESIGN, samples=300, seed=1)
    b = tolerance.analyse(DESIGN, samples=300, seed=1, physical=False)
    assert a.accuracy.mean.value > b.accuracy.mean.value
    assert a.to_dict()["settings"]["effects"]["compliance"] is True
    assert b.to_dict()["settings"]["effects"]["compliance"] is False
