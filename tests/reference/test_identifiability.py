"""Identifiable counts against an independent route and the literature.

Independent route: a stack built from central finite differences of
``model.tool_pose`` with respect to δ (not ``error_jacobian``, not identify's
chain), rotation rows as the relative rotation
``log(R(δ+h e_k)·R(δ−h e_k)ᵀ)/2h``, columns scaled (angles ÷ L) and rows
whitened (σ_pos, σ_pos/L) as calibration.identify documents. Its numerical
rank is read off the spectrum:

* FD noise floor: with h = 1e-6 on an arm of ~1 m, rounding gives entries
  wrong by ε·|p|/h ≈ 2e-10 and truncation h²/6·|p'''| ≈ 1e-13, so singular
  values that are zero in exact arithmetic come out near 1e-11…1e-9 of σ_1;
  columns that are exactly zero (the tool's rotations seen by position rows)
  come out at ~1e-30, below ε — clipped to 1e-14·σ_1 so that the separation
  between "exact zero" and "FD noise" is not mistaken for the rank gap;
* the rank is the count above the largest gap of log σ, and that gap must be
  clean: at least 5 decades, with the first dropped value below 1e-8·σ_1.

Literature counts (Everett, Hsu & Roth; Hollerbach & Wampler's review): a
complete, minimal model identifies 4R + 2P + 6 parameters with full-pose and
4R + 2P + 3 with position-only measurements for a generic tool point; a tool
point on the last joint's axis lowers the position-only count by two (the two
tilts of that axis act as translations of the point). The code computes the
rank; the formula is only compared with here.

Robots: PUMA 560 and UR5 (standard DH, DOMAIN.md §6), Franka Emika Panda
(modified DH as published in Franka's documentation, "Robot and interface
specifications": a = [0, 0, 0, 0.0825, −0.0825, 0, 0.088] (a_{i−1}),
d = [0.333, 0, 0.316, 0, 0.384, 0, 0], α = [0, −π/2, π/2, π/2, −π/2, π/2, π/2]
(α_{i−1}), flange d = 0.107 m), and the project's URDF fixture with a
prismatic joint (tests/data/urdf/mixed_chain.urdf) for the 2P term.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.identify import identify
from helpers import PUMA_A, PUMA_ALPHA, PUMA_D, uniform_tolerances
from tolerance.kinematics import KinematicModel
from tolerance.transforms import rotation_log

ROOT = Path(__file__).resolve().parents[2]
PI = np.pi
H = 1e-6                  # FD step [rad, m], see the module docstring
SIGMA = 5e-5              # [m] row weight; the rank does not depend on it
ZERO_CLIP = 1e-14         # relative: below this a singular value is an exact zero
MIN_GAP_DECADES = 5.0
M_CONF = 40
ON_AXIS, OFF_AXIS = (0.0, 0.0, 0.1), (0.05, 0.03, 0.1)


def _tool(xyz):
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


def puma(xyz):
    return KinematicModel.from_dh(PUMA_D, PUMA_A, PUMA_ALPHA, tool=_tool(xyz))


def ur5(xyz):
    return KinematicModel.from_dh([0.089159, 0, 0, 0.10915, 0.09465, 0.0823],
                                  [0, -0.425, -0.39225, 0, 0, 0],
                                  [PI / 2, 0, 0, PI / 2, -PI / 2, 0], tool=_tool(xyz))


def panda(xyz):
    # Tool point given in the flange frame, 0.107 m along joint 7's axis.
    return KinematicModel.from_mdh([0.333, 0, 0.316, 0, 0.384, 0, 0],
                                   [0, 0, 0, 0.0825, -0.0825, 0, 0.088],
                                   [0, -PI / 2, PI / 2, PI / 2, -PI / 2, PI / 2, PI / 2],
                                   tool=_tool(np.add(xyz, [0, 0, 0.107])))


def mixed(xyz):
    return KinematicModel.from_urdf(ROOT / "tests" / "data" / "urdf" / "mixed_chain.urdf",
                                    base="mount", tip="tcp", tool=_tool(xyz))


ROBOTS = {"puma": puma, "ur5": ur5, "panda": panda}


def _configurations(model, seed, n=M_CONF):
    rng = np.random.default_rng(seed)
    lo = np.maximum(model.limits[:, 0], -PI)
    hi = np.minimum(model.limits[:, 1], PI)
    return rng.uniform(lo, hi, size=(n, model.n_joints))


def fd_stack(model, q, pose):
    """Scaled, whitened stack from central differences of tool_pose in δ."""
    K, L = model.n_params, model.characteristic_length()
    blocks = []
    for qq in q:
        Tp, Tm = model.tool_pose(qq, H * np.eye(K)), model.tool_pose(qq, -H * np.eye(K))
        rows = [((Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * H)).T / SIGMA]
        if pose:
            w = rotation_log(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], -1, -2)) / (2 * H)
            rows.append(w.T / (SIGMA / L))
        blocks.append(np.concatenate(rows))
    ang = np.array([p.split(".")[1] in ("dalpha", "dbeta", "dgamma") for p in model.param_names])
    return np.concatenate(blocks) / np.where(ang, L, 1.0)


def fd_rank(A):
    s = np.linalg.svd(A, compute_uv=False)
    ls = np.log10(np.maximum(s / s[0], ZERO_CLIP))
    gaps = ls[:-1] - ls[1:]
    r = int(np.argmax(gaps)) + 1
    assert gaps[r - 1] >= MIN_GAP_DECADES, f"no clean gap: {np.round(ls, 1)}"
    assert s[r] < 1e-8 * s[0]
    return r


def literature_count(model, pose, on_axis):
    base = 4 * model.n_revolute + 2 * model.n_prismatic + (6 if pose else 3)
    return base - (2 if on_axis and not pose else 0)


CASES = [(r, t, p) for r in ROBOTS for t in ("on_axis", "off_axis") for p in (False, True)]


@pytest.mark.parametrize("robot, tool, pose", CASES,
                         ids=[f"{r}-{t}-{'pose' if p else 'position'}" for r, t, p in CASES])
def test_identifiable_count_matches_fd_rank_and_literature(robot, tool, pose):
    model = ROBOTS[robot](ON_AXIS if tool == "on_axis" else OFF_AXIS)
    q = _configurations(model, seed=len(robot) + 3 * pose)
    T = model.tool_pose(q)
    res = identify(model, q, T[:, :3, 3], measured_rotations=T[:, :3, :3] if pose else None,
                   noise_position=SIGMA)
    ref = fd_rank(fd_stack(model, q, pose))
    assert res.n_identifiable == ref
    assert res.n_identifiable == literature_count(model, pose, tool == "on_axis")
    assert res.generic_count == literature_count(model, pose, False)
    on_axis_note = any("tool point on the last joint's" in n for n in res.notes)
    assert on_axis_note == (tool == "on_axis" and not pose)
    if tool == "on_axis" and not pose:
        assert any("by -2" in n for n in res.notes)


@pytest.mark.parametrize("pose", [False, True], ids=["position", "pose"])
def test_prismatic_joint_counts_two(pose):
    model = mixed(OFF_AXIS)
    assert model.n_prismatic == 1
    q = _configurations(model, seed=5)
    T = model.tool_pose(q)
    res = identify(model, q, T[:, :3, 3], measured_rotations=T[:, :3, :3] if pose else None)
    assert res.n_identifiable == fd_rank(fd_stack(model, q, pose))
    assert res.n_identifiable == literature_count(model, pose, False)


def test_words_for_a_generic_tool_point():
    model = puma(OFF_AXIS)
    q = _configurations(model, seed=1, n=80)
    res = identify(model, q, model.tool_position(q))
    words = res.unidentifiable
    # Translations along joint 6's axis before and after the joint are one
    # thing (DOMAIN.md §5's example); the tool's rotations never move its point.
    assert "tool.dc ≡ +1·link5.dc" in words
    for k in ("dalpha", "dbeta", "dgamma"):
        assert f"tool.{k}: no effect on the measured quantity (position)" in words
    assert len(words) == model.n_params - res.n_identifiable
    assert len(res.kept) == res.n_identifiable
    # Kept in the documented fixed order: translations before rotations per transform.
    assert res.kept[:3] == ("base.da", "base.db", "base.dc")


def test_tool_point_on_last_axis_words_and_weak_directions():
    model = puma(ON_AXIS)
    rng = np.random.default_rng(7)
    q = _configurations(model, seed=7, n=80)
    t = np.tile([0.01 * PI / 180] * 3 + [5e-5] * 3, model.n_joints + 1)
    delta = rng.uniform(-1, 1, model.n_params) * t
    sigma = 1e-6
    meas = model.tool_position(q, delta) + sigma * rng.standard_normal((80, 3))
    cov = uniform_tolerances(model).delta_cov
    res = identify(model, q, meas, noise_position=sigma, tolerance_cov=cov)
    assert res.success, res.message
    assert res.n_identifiable == 25
    text = "\n".join(res.unidentifiable)
    # Joint 6's tilts (link5.dalpha, link5.dbeta) and zero offset (link5.dgamma)
    # are invisible at δ = 0:
    assert "link5.dgamma: no effect on the measured quantity (position)" in text
    assert any(w.startswith("link5.dalpha ≡") for w in res.unidentifiable)
    assert any(w.startswith("link5.dbeta ≡") for w in res.unidentifiable)
    # Away from the nominal (the true tool point is off the axis by ~tool.da/db)
    # the tilts become weakly visible: reported as weak, never fitted.
    weak = [w for w in res.weak_directions if not w.at_nominal]
    assert len(weak) == 2
    described = " ".join(w.description for w in weak)
    assert "link5.dalpha" in described and "link5.dbeta" in described
    x_hat = res.column_scale * res.theta
    for w in weak:
        assert w.std > w.spread
        assert abs(w.vector @ x_hat) < 1e-12
        assert np.linalg.norm(res.null_space.T @ w.vector) == pytest.approx(1.0, abs=1e-9)
    # Without tolerances there is nothing to weigh them against: a note only.
    plain = identify(model, q, meas, noise_position=sigma)
    assert plain.weak_directions == ()
    assert any("become visible at the estimate" in n for n in plain.notes)
