"""Tools mounted after calibration: a PUMA-class arm measured on its J6 axis
(robot.tool 100 mm out on the flange axis) and used with a tool 100 mm off
that axis, with and without a taught TCP. The per-tool figures are checked
against an independent simulation written here from the placement rule

    T_base_u = T_base_tool(q, δ) · T_tool⁻¹ · T_u · E(δ_u)

(its own E(δ), its own finite-difference measurement stack, its own
Σ-weighted completion and TCP teach), and the rules against what they must
never do."""
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.studies import prepare_calibration
from calibration.tools import tool_errors_after
from tolerance.decisions import calibration_and_decisions
from tolerance.propagate import robot_deltas, robot_metric
from tolerance.tools import forward_tool_metrics, mount_deltas
from helpers import rot as _rot, error_T as _E, placement as _placement

DESIGN = """\
schema_version: 1
name: PUMA-class arm, geometry only, a side tool
robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 671.8,  a: 0,     alpha: 90,  limits: [-160, 160]}
      - {name: J2, d: 0,      a: 431.8, alpha: 0,   limits: [-45, 225]}
      - {name: J3, d: 150.05, a: 20.3,  alpha: -90, limits: [-225, 45]}
      - {name: J4, d: 431.8,  a: 0,     alpha: 90,  limits: [-110, 170]}
      - {name: J5, d: 0,      a: 0,     alpha: -90, limits: [-100, 100]}
      - {name: J6, d: 0,      a: 0,     alpha: 0,   limits: [-266, 266]}
  tool: {xyz: [0, 0, 100], units: {length: mm}}       # the tracker target, on the J6 axis
  tools:
    side:
      xyz: [100, 0, 100]                               # 100 mm off the J6 axis
      rpy: [0, 0, 30]
      units: {length: mm, angle: deg}
      mount: {da: ±0.02 mm, db: ±0.02 mm, dc: ±0.02 mm, dgamma: ±0.01 deg}
      tcp_calibration: TCP
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}
  transforms:
    base: {da: ±0.2 mm, db: ±0.2 mm, dc: ±0.2 mm, dalpha: ±0.03 deg, dbeta: ±0.03 deg,
           dgamma: ±0.03 deg}
    link4: {dgamma: ±0.03 deg}
    link5: {dgamma: ±0.03 deg}                          # the J6 zero
    tool: {da: ±0.1 mm, db: ±0.1 mm, dc: +0.2/-0.1 mm, distribution: uniform}
workspace:
  poses: 64
spec:
  accuracy: 50 mm
  metric: max
  yield: 0.95
  after_calibration: 0.2 mm
analysis:
  samples: 300
  seed: 2
calibration:
  measurements: 40
  measure: position
  noise: {position: 0.02 mm}
  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  poses: {select: random}
  validation_poses: 100
  robots: 128
  max_robots: 128
"""


def _load(tmp, tcp):
    p = Path(tmp) / f"side_{tcp}.yaml"
    p.write_text(DESIGN.replace("TCP", tcp))
    return tolerance.load_design(p)


# -- the independent simulation -----------------------------------------------------------


T_TOOL = _placement([0, 0, 100], [0, 0, 0])
T_SIDE = _placement([100, 0, 100], [0, 0, 30])
T_REL = np.linalg.inv(T_TOOL) @ T_SIDE


def _side_poses(model, q, delta, mount=None):
    """Tool frames of the side tool by the placement rule (V, 4, 4)."""
    Tm = _E(mount) if mount is not None else np.eye(4)
    return model.tool_pose(q, delta) @ T_REL @ Tm


def _stack_fd(model, q, h=1e-7):
    """∂p/∂δ of the measured point at the measurement poses, central differences."""
    n = model.n_params
    cols = []
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        cols.append(((model.tool_position(q, e) - model.tool_position(q, -e)) / (2 * h)).ravel())
    return np.array(cols).T


def test_forward_per_tool_figures_follow_the_placement_rule(tmp_path):
    d = _load(tmp_path, "none")
    from tolerance.analysis import design_poses
    poses = design_poses(d, 2)
    got = forward_tool_metrics(d, poses, samples=200, seed=2, metric="max")["side"]
    deltas = robot_deltas(d.tolerances, 2, 0, 200)
    mounts = mount_deltas(d.tool_mounts, seed=2, start=0, stop=200)
    nominal = _side_poses(d.model, poses, np.zeros(d.model.n_params))[:, :3, 3]
    mine = np.array([np.linalg.norm(_side_poses(d.model, poses, deltas[r], mounts[r])[:, :3, 3]
                                    - nominal, axis=1).max() for r in range(200)])
    np.testing.assert_allclose(got, mine, rtol=0, atol=1e-12)
    # the mount inputs are tools.side.*, 4 of them, never among the robot's
    assert d.tool_mounts.names == ["tools.side.dgamma", "tools.side.da", "tools.side.db",
                                   "tools.side.dc"]
    assert not set(d.tool_mounts.names) & set(d.tolerances.names)


@pytest.mark.parametrize("tcp", ["none", "position"])
def test_after_calibration_per_tool_errors_match_an_independent_simulation(tmp_path, tcp):
    d = _load(tmp_path, tcp)
    prep = prepare_calibration(d, robots=24)
    got = tool_errors_after(d, prep)["side"]
    model, tol, val = d.model, d.tolerances, prep.validation
    A = _stack_fd(model, prep.q)
    S, mu = tol.delta_cov, tol.delta_mean
    Pi = S @ A.T @ np.linalg.pinv(A @ S @ A.T, rcond=1e-10) @ A      # Σ-weighted completion
    mounts = mount_deltas(d.tool_mounts, seed=d.analysis.seed, start=0, stop=24)
    for r in range(24):
        true = _side_poses(model, val, prep.main.deltas_true[r], mounts[r])[:, :3, 3]
        hat = mu + Pi @ (prep.main.deltas_hat[r] - mu)
        pred = _side_poses(model, val, hat)
        e = true - pred[:, :3, 3]
        if tcp == "position":                # the taught point: constant in the tool frame
            Ru = pred[:, :3, :3]
            c = np.mean(np.einsum("vji,vj->vi", Ru, e), axis=0)
            e = e - Ru @ c
        np.testing.assert_allclose(got[r], np.linalg.norm(e, axis=1), rtol=0, atol=2e-9)


@pytest.fixture(scope="module", params=["none", "position"])
def decided(request, tmp_path_factory):
    d = _load(tmp_path_factory.mktemp(request.param), request.param)
    cal, inv = calibration_and_decisions(d)
    return request.param, d, cal, inv.to_dict()


def test_no_invisible_input_that_moves_the_tool_is_loosened(decided):
    tcp, d, cal, out = decided
    recs = {r["name"]: r for r in out["recommendations"]}
    assert out["after"]["verdict"] == "met"           # so loosening is on the table
    assert any(r["action"] == "loosen" for r in recs.values())
    invisible = set(out["settings"]["tools"]["invisible_to_measurement"])
    assert {"link5.dgamma", "tool.dbeta", "tool.dgamma"} <= invisible
    assert "link5.dalpha" not in invisible            # a tilt of J6 moves the measured point
    for name, r in recs.items():
        moves = r["per_tool"]["side"]["effect_after_mm"] > 1e-6
        if r["invisible_to_measurement"] and moves:
            assert r["action"] in ("keep", "tighten") and "tool side" in r["reason"], r
    # the tool's own mount is never identified: all of it stays, never loosened
    for m in d.tool_mounts.names:
        assert recs[m]["action"] != "loosen"
        if tcp == "none":
            b, a = (recs[m]["per_tool"]["side"][k] for k in ("effect_before_mm",
                                                             "effect_after_mm"))
            assert a == pytest.approx(b, rel=1e-12)
    # the J6 zero and the tool frame's rotation about the J6 axis: the same
    # effect at the tool (a taught TCP removes both)
    groups = out["settings"]["tools"]["together"]
    assert any({"link5.dgamma", "tool.dgamma"} <= set(g) for g in groups) == (tcp == "none")
    # what a 6-DoF instrument would see: nothing is left for it once the TCP is taught
    assert any("6-DoF instrument" in n for n in out["notes"]) == (tcp == "none")


def test_a_taught_tcp_removes_the_j6_zero_and_keeps_the_axis_tilts(decided):
    tcp, d, cal, out = decided
    recs = {r["name"]: r for r in out["recommendations"]}
    after = {n: r["per_tool"]["side"]["effect_after_mm"] for n, r in recs.items()}
    tilts = after["link5.dalpha"], after["link5.dbeta"]
    assert min(tilts) > 1e-3                                     # the axis tilts stay
    if tcp == "position":
        assert after["link5.dgamma"] < 1e-9                      # constant in the flange frame
        assert recs["link5.dgamma"]["action"] != "tighten"
        assert max(after[m] for m in d.tool_mounts.names) < 1e-9  # the translations are taught
    else:
        # a J6 zero error rotates the 100 mm offset by its angle: σ·100 mm (first order)
        sigma = np.radians(0.03) / 3
        assert after["link5.dgamma"] == pytest.approx(sigma * 0.1 * 1e3, rel=1e-6)
        assert recs["link5.dgamma"]["action"] == "keep"
    # the per-tool figures are judged, and judge the robots: every used tool passes
    side = out["after"]["per_tool"]["side"]
    assert out["after"]["judged_on"] == "every used tool: side"
    assert out["after"]["yield"] == side["yield"]
    assert set(side) >= {"rms_mm", "yield", "verdict", "yield_ci", "robots_needed_for_confidence"}


def test_tcp_noise_adds_its_own_offset_and_nothing_else(tmp_path):
    # The teach removes the part of the error constant in the tool frame, so the
    # rest is orthogonal to any constant offset: a taught point off by n adds
    # exactly |n|² to the robot's mean square over the poses.
    d0 = _load(tmp_path, "position")
    p = tmp_path / "noisy_teach.yaml"
    p.write_text(DESIGN.replace("TCP", "position\n      tcp_noise: 0.05 mm"))
    d1 = tolerance.load_design(p)
    prep = prepare_calibration(d0, robots=12)
    e0 = tool_errors_after(d0, prep)["side"]
    e1 = tool_errors_after(d1, prep)["side"]
    from tolerance.sampling import Stream, block_rng
    n = np.array([block_rng(d1.analysis.seed, Stream.TCP_TEACH, r).standard_normal((1, 3))[0]
                  for r in range(12)]) * 0.05e-3
    np.testing.assert_allclose(np.mean(e1 ** 2, axis=1) - np.mean(e0 ** 2, axis=1),
                               np.sum(n ** 2, axis=1), rtol=1e-6, atol=1e-15)
