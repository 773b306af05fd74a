"""Stiffness curves, gravity torques, bearing moments and joint deflection.

References come from routes independent of ``tolerance.compliance``:
- the three-segment curve: its breakpoints and slopes written out by hand;
- gravity torques: Pinocchio models parsed from URDF text written in this
  file (``pin.buildModelFromXML`` / ``buildModelFromUrdf``), and central
  finite differences of the potential energy V = −Σ m·g·r_com;
- bearing moments and deflections: hand formulas for small arms (lever arms,
  Σ m·(g × r), exact trigonometry of a planar two-link arm).

Tolerances: Pinocchio vs Pinocchio on the same geometry agree to rounding
(~1e-13 N·m for torques of ~100 N·m); 1e-10 N·m leaves margin and still
catches any wrong frame (≥ 1e-3 N·m). Central differences with h = 1e-6 rad
have truncation error ~h²·V''' ≈ 1e-10 and rounding ~1e-16·V/h ≈ 1e-9 N·m,
so 1e-7 N·m. Fixed points solved by hand to 1e-15 rad: 1e-13 rad / m.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tolerance.compliance import (MAX_PASSES, PASS_TOL, ComplianceModel, GravityModel,
                                    HarmonicDriveStiffness, LinearStiffness,
                                    encoder_resolution, perturb_masses)
from helpers import PUMA_A, PUMA_ALPHA, PUMA_D, puma
from tolerance.kinematics import KinematicModel

G0 = 9.81
# Harmonic drives of DOMAIN.md §6 (orders of magnitude from a maker's catalogue)
HD25 = dict(T1=14.0, T2=48.0, K1=3.1e4, K2=5.0e4, K3=5.7e4)
HD32 = dict(T1=29.0, T2=108.0, K1=6.7e4, K2=1.1e5, K3=1.2e5)
# PUMA 560 masses and centres of mass, Armstrong, Khatib & Burdick (1986) as
# tabulated in Corke's Robotics Toolbox (mdl_puma560), in the DH frame at the
# end of row i. Link 1's mass is 0 there; the tests give it 5 kg at an
# off-axis point (a made-up value) so that the bearing moments see it.
PUMA_M = [5.0, 17.4, 4.8, 0.82, 0.34, 0.09]
PUMA_R_DH = [[0.01, -0.02, 0.05], [-0.3638, 0.006, 0.2275], [-0.0203, -0.0141, 0.070],
             [0.0, 0.019, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.032]]
PAYLOAD = 2.0
ATOL_PIN = 1e-10    # [N·m], see the module docstring
ATOL_FD = 1e-7      # [N·m]


def _dh_row(i):
    """Tz(d_i)·Tx(a_i)·Rx(α_i), written out from the DH table."""
    d, a, al = PUMA_D[i], PUMA_A[i], PUMA_ALPHA[i]
    c, s = np.cos(al), np.sin(al)
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    T[:3, 3] = [a, 0.0, d]
    return T


def _puma_links():
    """(mass, com in the joint-i frame): com_joint = row_i · com_DH."""
    return [(m, (_dh_row(i) @ np.r_[r, 1.0])[:3]) for i, (m, r) in
            enumerate(zip(PUMA_M, PUMA_R_DH))]


def _puma_gravity(payload=PAYLOAD):
    model = puma()
    return GravityModel(model, _puma_links(), payload=(payload, model.shapes[-1][:3, 3]))


def _inertial(mass, com):
    com = [float(c) for c in com]
    return (f'<inertial><origin xyz="{com[0]!r} {com[1]!r} {com[2]!r}"/>'
            f'<mass value="{float(mass)!r}"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" '
            f'ixz="0" iyz="0"/></inertial>')


def _puma_urdf():
    """PUMA as URDF text from the DH table: joint i+1 origin = DH row i
    (xyz = (a, 0, d), rpy = (α, 0, 0)), masses at their DH-frame coms, a
    payload on a fixed joint at the tool point, and the two bearing joints
    (x, then y) at the root."""
    links, com = [], _puma_links()
    parts = ['<robot name="puma">', '<link name="world"/>', '<link name="bx"/>',
             '<link name="base"/>',
             '<joint name="bearing_x" type="revolute"><parent link="world"/>'
             '<child link="bx"/><axis xyz="1 0 0"/>'
             '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>',
             '<joint name="bearing_y" type="revolute"><parent link="bx"/>'
             '<child link="base"/><axis xyz="0 1 0"/>'
             '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>']
    parent = "base"
    for i in range(6):
        xyz = "0 0 0" if i == 0 else f"{float(PUMA_A[i - 1])!r} 0 {float(PUMA_D[i - 1])!r}"
        rpy = "0 0 0" if i == 0 else f"{float(PUMA_ALPHA[i - 1])!r} 0 0"
        m, c = com[i]
        parts.append(f'<link name="l{i + 1}">{_inertial(m, c)}</link>')
        parts.append(f'<joint name="j{i + 1}" type="revolute"><parent link="{parent}"/>'
                     f'<child link="l{i + 1}"/><origin xyz="{xyz}" rpy="{rpy}"/>'
                     f'<axis xyz="0 0 1"/><limit lower="-4" upper="4" effort="1" '
                     f'velocity="1"/></joint>')
        parent = f"l{i + 1}"
        links.append(parent)
    # the tool point of helpers.puma(): DH row 6 (identity) then Tz(0.1)
    parts.append(f'<link name="payload">{_inertial(PAYLOAD, (0.0, 0.0, 0.0))}</link>')
    parts.append('<joint name="payload_joint" type="fixed"><parent link="l6"/>'
                 '<child link="payload"/><origin xyz="0 0 0.1"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


# -- encoders -------------------------------------------------------------------------
def test_encoder_resolution_of_the_seed():
    # seed: 360°/2500 counts on the motor, 1:100 reduction
    assert encoder_resolution(2500, 100) == pytest.approx(2 * np.pi / 250000, rel=1e-15)


@pytest.mark.parametrize("args", [(0, 100), (2500, -1), (np.nan, 1)])
def test_encoder_resolution_rejects_bad_input(args):
    with pytest.raises(ValueError, match="must be a positive"):
        encoder_resolution(*args)


# -- stiffness curves -------------------------------------------------------------------
def test_harmonic_drive_curve_at_its_breakpoints():
    hd = HarmonicDriveStiffness(**HD32)
    T1, T2, K1, K2, K3 = (HD32[k] for k in ("T1", "T2", "K1", "K2", "K3"))
    f1, f2 = T1 / K1, T1 / K1 + (T2 - T1) / K2          # by hand
    assert hd.deflection(0.0) == 0.0
    assert hd.deflection(T1) == pytest.approx(f1, rel=1e-15)
    assert hd.deflection(T2) == pytest.approx(f2, rel=1e-15)
    assert hd.deflection(2 * T2) == pytest.approx(f2 + T2 / K3, rel=1e-15)
    eps = 1e-9
    for T in (T1, T2):                                   # continuity
        assert abs(hd.deflection(T + eps) - hd.deflection(T - eps)) < 2 * eps / K1 + 1e-18
    h = 1e-3                                             # slopes inside each segment
    for T, K in ((T1 / 2, K1), ((T1 + T2) / 2, K2), (2 * T2, K3)):
        slope = (hd.deflection(T + h) - hd.deflection(T - h)) / (2 * h)
        assert slope == pytest.approx(1.0 / K, rel=1e-9)
    T = np.linspace(-3 * T2, 3 * T2, 601)               # odd symmetry, monotone
    np.testing.assert_array_equal(hd.deflection(-T), -hd.deflection(T))
    assert np.all(np.diff(hd.deflection(T)) > 0)
    assert hd.deflection(T[:600].reshape(3, -1)).shape == (3, 200)
    assert hd.linear_compliance == 1.0 / K1


def test_linear_stiffness():
    s = LinearStiffness(2.5e4)
    np.testing.assert_array_equal(s.deflection([[-50.0, 25.0]]), [[-50.0 / 2.5e4, 1e-3]])
    assert s.linear_compliance == 1 / 2.5e4


@pytest.mark.parametrize("kw, match", [
    (dict(HD25, T1=48.0, T2=14.0), "T1 < T2"),
    (dict(HD25, T2=14.0), "T1 < T2"),
    (dict(HD25, K2=-5.0e4), "K2 must be a positive"),
    (dict(HD25, T1=0.0), "T1 must be a positive"),
])
def test_harmonic_drive_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        HarmonicDriveStiffness(**kw)


def test_linear_stiffness_validation():
    with pytest.raises(ValueError, match="k must be a positive"):
        LinearStiffness(0.0)


# -- gravity torques -------------------------------------------------------------------
def test_puma_gravity_matches_pinocchio_from_urdf():
    gm = _puma_gravity()
    ref = pin.buildModelFromXML(_puma_urdf())
    assert ref.nq == 8
    data = ref.createData()
    rng = np.random.default_rng(11)
    q = rng.uniform(-np.pi, np.pi, (200, 6))
    tilt = rng.uniform(-0.01, 0.01, (200, 2))
    tilt[:50] = 0.0
    want = np.array([pin.computeGeneralizedGravity(ref, data, np.r_[t, qq])
                     for t, qq in zip(tilt, q)])
    got = gm.generalized_gravity(q, tilt)
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL_PIN)
    np.testing.assert_allclose(gm.torques(q[:50]), want[:50, 2:], rtol=0, atol=ATOL_PIN)
    np.testing.assert_allclose(gm.bearing_moments(q[:50]), want[:50, :2], rtol=0,
                               atol=ATOL_PIN)
    assert np.max(np.abs(want[:, 3])) > 10.0        # the check is not vacuous


def _potential(model, links, payload, q, gravity=(0.0, 0.0, -G0)):
    """V(q) = −Σ m·g·r_com, com positions by the chain product written here."""
    J = model.joint_transforms(q)
    T = model.shapes[0]
    V = 0.0
    for i, (m, c) in enumerate(links):
        T = T @ J[i]
        V -= m * np.dot(gravity, (T @ np.r_[c, 1.0])[:3])
        if i == model.n_joints - 1 and payload is not None:
            V -= payload[0] * np.dot(gravity, (T @ np.r_[payload[1], 1.0])[:3])
        T = T @ model.shapes[i + 1]
    return V


def _fd_torques(model, links, payload, q, h=1e-6, **kw):
    n = model.n_joints
    return np.array([(_potential(model, links, payload, q + h * e, **kw)
                      - _potential(model, links, payload, q - h * e, **kw)) / (2 * h)
                     for e in np.eye(n)])


def test_puma_gravity_is_the_gradient_of_the_potential():
    """g(q) = +∂V/∂q: the torque the drive supplies (sign convention)."""
    gm = _puma_gravity()
    rng = np.random.default_rng(5)
    for q in rng.uniform(-np.pi, np.pi, (20, 6)):
        fd = _fd_torques(gm.model, gm.links, gm.payload, q)
        np.testing.assert_allclose(gm.torques(q), fd, rtol=0, atol=ATOL_FD)


UNALIGNED_URDF = """<robot name="unaligned">
  <link name="base"/>
  <link name="l1">{i1}</link><link name="l2">{i2}</link><link name="l3">{i3}</link>
  <link name="l4">{i4}</link><link name="l5">{i5}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0 0.2" rpy="0.1 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0 0.2 0.3"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j4" type="prismatic"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.1 0 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.2" upper="0.2" effort="1" velocity="1"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0 0 0.1" rpy="0.3 -0.2 0.1"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""
UNALIGNED_LINKS = [(2.0, (0.05, 0.02, 0.1)), (3.0, (0.2, 0.0, 0.01)), (1.5, (0.1, 0.05, 0.0)),
                   (1.0, (0.0, 0.0, 0.05)), (0.5, (0.02, 0.0, 0.03))]


def test_unaligned_and_prismatic_axes_match_pinocchio_from_urdf(tmp_path):
    text = UNALIGNED_URDF.format(**{f"i{k + 1}": _inertial(*mc)
                                    for k, mc in enumerate(UNALIGNED_LINKS)})
    path = tmp_path / "unaligned.urdf"
    path.write_text(text)
    model = KinematicModel.from_urdf(path)
    assert model.joint_types[3] == "prismatic"
    gravity = (0.3, -0.5, -9.7)                         # a tilted gravity vector too
    gm = GravityModel(model, UNALIGNED_LINKS, gravity=gravity)
    ref = pin.buildModelFromUrdf(str(path))
    ref.gravity = pin.Motion(np.r_[gravity, 0.0, 0.0, 0.0])
    data = ref.createData()
    rng = np.random.default_rng(2)
    q = rng.uniform(-2.0, 2.0, (100, 5))
    q[:, 3] *= 0.1
    want = np.array([pin.computeGeneralizedGravity(ref, data, qq) for qq in q])
    np.testing.assert_allclose(gm.torques(q), want, rtol=0, atol=ATOL_PIN)
    fd = _fd_torques(model, UNALIGNED_LINKS, None, q[0], gravity=gravity)
    np.testing.assert_allclose(gm.torques(q[0]), fd, rtol=0, atol=ATOL_FD)


def test_vertical_first_axis_has_no_gravity_torque():
    gm = _puma_gravity()
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (100, 6))
    tau = gm.torques(q)
    assert np.max(np.abs(tau[:, 0])) < 1e-12
    assert np.max(np.abs(tau[:, 1])) > 10.0


def test_torques_keep_the_batch_shape():
    gm = _puma_gravity()
    q = np.random.default_rng(1).uniform(-1, 1, (2, 3, 6))
    assert gm.torques(q).shape == (2, 3, 6)
    assert gm.bearing_moments(q).shape == (2, 3, 2)
    np.testing.assert_array_equal(gm.torques(q)[1, 2], gm.torques(q[1, 2]))


# -- bearing moments ----------------------------------------------------------------------
def _two_joint_arm():
    """Vertical joint 1 at height 0.5, a horizontal joint 2 about y at
    (L1, 0, 0.2) in joint 1's frame, tool at L2 along joint 2's x."""
    L1, L2 = 0.3, 0.6
    shapes = np.stack([np.eye(4)] * 3)
    shapes[0, :3, 3] = [0, 0, 0.5]
    shapes[1, :3, 3] = [L1, 0, 0.2]
    shapes[2, :3, 3] = [L2, 0, 0]
    model = KinematicModel(shapes, ["revolute"] * 2, [[0, 0, 1], [0, 1, 0]])
    return model, L1, L2


def test_bearing_moments_by_hand():
    model, L1, L2 = _two_joint_arm()
    m1, c1 = 4.0, np.array([0.1, 0.0, 0.1])
    m2, c2 = 3.0, 0.25
    mp = 1.5
    gm = GravityModel(model, [(m1, c1), (m2, (c2, 0.0, 0.0))], payload=(mp, (L2, 0, 0)))
    g = np.array([0.0, 0.0, -G0])
    for q1, q2 in [(0.0, 0.0), (0.7, -0.4), (-2.0, 1.2), (np.pi / 2, np.pi / 2)]:
        c, s = np.cos(q1), np.sin(q1)
        r1 = np.array([c1[0] * c, c1[0] * s, 0.5 + c1[2]])
        j2 = np.array([L1 * c, L1 * s, 0.7])
        u = np.array([c * np.cos(q2), s * np.cos(q2), -np.sin(q2)])   # link 2's x axis
        r2, rp = j2 + c2 * u, j2 + L2 * u
        M = m1 * np.cross(g, r1) + m2 * np.cross(g, r2) + mp * np.cross(g, rp)
        np.testing.assert_allclose(gm.bearing_moments([q1, q2]), M[:2], rtol=0, atol=1e-12)
        tau2 = -G0 * (m2 * c2 + mp * L2) * np.cos(q2)                  # lever arms
        np.testing.assert_allclose(gm.torques([q1, q2]), [0.0, tau2], rtol=0, atol=1e-12)


def test_bearing_tilts_the_arm_towards_its_reach():
    """Arm along +x: M_y = −g·Σ m x < 0 supplied, tilt t_y = −M_y/k > 0, and
    Ry(t_y) moves +x down (towards −z). By hand, with the mass at
    (x, 0, z) = (L1 + 0.5, 0, 0.7) and the moment on the tilted arm:
    t = g·m·(x·cos t + z·sin t)/k."""
    model, L1, L2 = _two_joint_arm()
    m, x, z = 10.0, L1 + 0.5, 0.7
    gm = GravityModel(model, [(0.0, (0, 0, 0)), (m, (0.5, 0, 0))])
    kb = 1e5
    d = ComplianceModel(gm, bearing_stiffness=kb).deflect([0.0, 0.0])
    t = 0.0
    for _ in range(50):
        t = G0 * m * (x * np.cos(t) + z * np.sin(t)) / kb
    assert d.tilt[1] == pytest.approx(t, rel=1e-12) and t > 0
    assert d.tilt[0] == 0.0
    assert gm.bearing_moments([0.0, 0.0])[1] == pytest.approx(-G0 * m * x, rel=1e-14)
    np.testing.assert_allclose(d.tilt, -d.bearing_moments / kb, rtol=1e-9)
    np.testing.assert_array_equal(d.q_link, [0.0, 0.0])   # rigid drives
    from tolerance.transforms import rot_x, rot_y
    p = rot_x(d.tilt[0]) @ rot_y(d.tilt[1]) @ model.tool_position(d.q_link)
    assert p[2] < model.tool_position([0.0, 0.0])[2]


# -- deflection: planar two-link arm by hand --------------------------------------------------
L1_P, L2_P = 0.5, 0.4
M1, C1, M2, C2, MP = 6.0, 0.2, 3.0, 0.15, 2.0


def _planar():
    """Two joints about y (horizontal), links along x: gravity loads both."""
    shapes = np.stack([np.eye(4)] * 3)
    shapes[1, 0, 3], shapes[2, 0, 3] = L1_P, L2_P
    model = KinematicModel(shapes, ["revolute"] * 2, [[0, 1, 0], [0, 1, 0]])
    gm = GravityModel(model, [(M1, (C1, 0, 0)), (M2, (C2, 0, 0))], payload=(MP, (L2_P, 0, 0)))
    return model, gm


def _tau_by_hand(t1, t2):
    """Drive torques = −g·Σ m·(horizontal lever arm from the joint)."""
    c1, c12 = np.cos(t1), np.cos(t1 + t2)
    tau1 = -G0 * (M1 * C1 * c1 + M2 * (L1_P * c1 + C2 * c12) + MP * (L1_P * c1 + L2_P * c12))
    tau2 = -G0 * (M2 * C2 + MP * L2_P) * c12
    return np.array([tau1, tau2])


def _tool_by_hand(t1, t2):
    """Rotation by θ about y takes x to (cos θ, 0, −sin θ)."""
    return np.array([L1_P * np.cos(t1) + L2_P * np.cos(t1 + t2), 0.0,
                     -L1_P * np.sin(t1) - L2_P * np.sin(t1 + t2)])


def _hd_by_hand(T, T1, T2, K1, K2, K3):
    a = abs(T)
    f = a / K1 if a <= T1 else (T1 / K1 + (a - T1) / K2 if a <= T2 else
                                T1 / K1 + (T2 - T1) / K2 + (a - T2) / K3)
    return np.sign(T) * f


@pytest.mark.parametrize("kind", ["linear", "harmonic"])
def test_planar_deflection_by_hand(kind):
    model, gm = _planar()
    if kind == "linear":
        k = (2.0e3, 1.0e3)           # soft, to make the effect large
        drives = {0: LinearStiffness(k[0]), 1: LinearStiffness(k[1])}
        phi = [lambda T, kk=kk: T / kk for kk in k]
    else:
        drives = {0: HarmonicDriveStiffness(**HD25), 1: HarmonicDriveStiffness(
            T1=2.0, T2=6.0, K1=3.0e3, K2=5.0e3, K3=6.0e3)}
        phi = [lambda T: _hd_by_hand(T, **HD25),
               lambda T: _hd_by_hand(T, 2.0, 6.0, 3.0e3, 5.0e3, 6.0e3)]
    cm = ComplianceModel(gm, drives)
    for qm in ([0.0, 0.0], [0.4, -0.9], [-0.6, 1.3], [1.2, 0.2]):
        qm = np.array(qm)
        np.testing.assert_allclose(gm.torques(qm), _tau_by_hand(*qm), rtol=0, atol=1e-12)
        ql = qm.copy()
        for _ in range(100):                     # the fixed point, by hand
            tau = _tau_by_hand(*ql)
            ql = qm - np.array([phi[0](tau[0]), phi[1](tau[1])])
        d = cm.deflect(qm)
        np.testing.assert_allclose(d.q_link, ql, rtol=0, atol=1e-13)
        assert d.iterations <= MAX_PASSES and d.residual < PASS_TOL and d.converged
        p = model.tool_position(d.q_link)
        np.testing.assert_allclose(p, _tool_by_hand(*ql), rtol=0, atol=1e-13)
        # small-angle formula: dp ≈ ∂p/∂θ · dθ, by hand
        dth = ql - qm
        s1, s12 = np.sin(qm[0]), np.sin(qm.sum())
        c1, c12 = np.cos(qm[0]), np.cos(qm.sum())
        Jp = np.array([[-L1_P * s1 - L2_P * s12, -L2_P * s12], [0, 0],
                       [-L1_P * c1 - L2_P * c12, -L2_P * c12]])
        dp = p - model.tool_position(qm)
        np.testing.assert_allclose(dp, Jp @ dth, rtol=0,
                                   atol=(L1_P + L2_P) * np.max(np.abs(dth)) ** 2)


def test_horizontal_arm_sags():
    """Sign check: the drive supplies a negative torque about +y, the link
    lags by −φ(g) > 0 and the tool point goes down."""
    model, gm = _planar()
    cm = ComplianceModel(gm, {0: LinearStiffness(1e4), 1: LinearStiffness(1e4)})
    d = cm.deflect([0.0, 0.0])
    assert np.all(d.torques < 0) and np.all(d.q_link > 0)
    assert model.tool_position(d.q_link)[2] < 0.0


def test_deflect_stops_on_its_own_and_ignores_the_batch():
    gm = _puma_gravity()
    cm = ComplianceModel(gm, {1: HarmonicDriveStiffness(**HD32),
                              2: HarmonicDriveStiffness(**HD25)}, bearing_stiffness=2e6)
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, (40, 6))
    d = cm.deflect(q)
    assert d.converged and np.all(d.iterations <= 6)
    # the equation holds at the solution
    g = gm.generalized_gravity(d.q_link, d.tilt)
    phi = np.zeros_like(q)
    phi[:, 1] = cm.drives[1].deflection(g[:, 3])
    phi[:, 2] = cm.drives[2].deflection(g[:, 4])
    np.testing.assert_allclose(d.q_link, q - phi, rtol=0, atol=1e-14)
    np.testing.assert_allclose(d.tilt, -g[:, :2] / 2e6, rtol=0, atol=1e-14)
    for k in (0, 17, 39):
        one = cm.deflect(q[k])
        np.testing.assert_array_equal(one.q_link, d.q_link[k])
        np.testing.assert_array_equal(one.tilt, d.tilt[k])
    np.testing.assert_array_equal(d.q_link[:, [0, 3, 4, 5]], q[:, [0, 3, 4, 5]])


def test_first_joint_compliance_acts_only_through_the_bearing():
    gm = _puma_gravity()
    q = np.random.default_rng(6).uniform(-np.pi, np.pi, (20, 6))
    d = ComplianceModel(gm, {0: LinearStiffness(1.0e3)}).deflect(q)
    np.testing.assert_allclose(d.q_link, q, rtol=0, atol=1e-15)


def test_compliance_grows_with_payload():
    model = puma()
    gm = _puma_gravity(payload=0.0)
    drives = {1: HarmonicDriveStiffness(**HD32), 2: HarmonicDriveStiffness(**HD25)}
    q = np.random.default_rng(8).uniform(-np.pi, np.pi, (64, 6))
    rms = []
    for mp in (0.0, 1.0, 2.0, 5.0):
        d = ComplianceModel(gm.with_payload(mp, model.shapes[-1][:3, 3]), drives).deflect(q)
        dp = model.tool_position(d.q_link) - model.tool_position(q)
        rms.append(np.sqrt(np.mean(np.sum(dp ** 2, axis=1))))
    assert np.all(np.diff(rms) > 0), rms


# -- validation and helpers -----------------------------------------------------------------
def test_gravity_model_validation():
    model = puma()
    with pytest.raises(ValueError, match="one \\(mass, com\\) pair per joint"):
        GravityModel(model, [(1.0, (0, 0, 0))] * 5)
    with pytest.raises(ValueError, match=r"links\[2\]: mass must be ≥ 0"):
        GravityModel(model, [(1.0, (0, 0, 0))] * 2 + [(-1.0, (0, 0, 0))] * 4)
    with pytest.raises(ValueError, match="payload: com must be"):
        GravityModel(model, [(1.0, (0, 0, 0))] * 6, payload=(1.0, (0, 0)))
    with pytest.raises(ValueError, match="gravity must be"):
        GravityModel(model, [(1.0, (0, 0, 0))] * 6, gravity=(0, -9.81))


def test_compliance_model_validation():
    gm = _puma_gravity()
    with pytest.raises(ValueError, match="joint index must be an integer in 0 … 5"):
        ComplianceModel(gm, {6: LinearStiffness(1e4)})
    with pytest.raises(ValueError, match="must be a stiffness model"):
        ComplianceModel(gm, {1: 1e4})
    with pytest.raises(ValueError, match="bearing_stiffness must be"):
        ComplianceModel(gm, bearing_stiffness=-1.0)
    cm = ComplianceModel(gm, {1: LinearStiffness(1e4), 2: None}, bearing_stiffness=(1e6, 2e6))
    np.testing.assert_array_equal(cm.linear_compliances, [0, 1e-4, 0, 0, 0, 0])
    np.testing.assert_array_equal(cm.bearing_compliance, [1e-6, 5e-7])


def test_gravity_on_the_actual_geometry():
    """deltas= builds the chain on As_i·E(δ_i): the same as a model whose
    shapes are those products."""
    from tolerance.transforms import error_transform
    model = puma()
    delta = np.random.default_rng(3).normal(0, 1e-3, model.n_params)
    shapes = model.shapes @ error_transform(delta.reshape(7, 6))
    moved = KinematicModel(shapes, model.joint_types, model.axes, offsets=model.offsets)
    q = np.random.default_rng(4).uniform(-2, 2, (10, 6))
    a = GravityModel(model, _puma_links(), deltas=delta).generalized_gravity(q)
    b = GravityModel(moved, _puma_links()).generalized_gravity(q)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_perturb_masses():
    gm = _puma_gravity()
    a = perturb_masses(gm, 0.1, rng=np.random.default_rng(1), payload_tolerance=0.2)
    b = perturb_masses(gm, 0.1, rng=np.random.default_rng(1), payload_tolerance=0.2)
    np.testing.assert_array_equal(a.masses, b.masses)
    assert a.payload_mass == b.payload_mass != gm.payload_mass
    assert np.all(np.abs(a.masses / gm.masses - 1) <= 0.1)
    assert abs(a.payload_mass / gm.payload_mass - 1) <= 0.2
    assert np.any(a.masses != gm.masses)
    np.testing.assert_array_equal(a.coms, gm.coms)
    same = perturb_masses(gm, 0.0, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(same.masses, gm.masses)
    assert same.payload_mass == gm.payload_mass
    cm = ComplianceModel(gm, {1: LinearStiffness(1e4)})
    cp = cm.perturbed(0.1, rng=np.random.default_rng(1), payload_tolerance=0.2)
    np.testing.assert_array_equal(cp.gravity.masses, a.masses)
    assert cp.drives == cm.drives
    with pytest.raises(ValueError, match="rng must be"):
        perturb_masses(gm, 0.1, rng=1)


def test_tilted_gravity_and_bearing_tilt_match_pinocchio():
    # a gravity vector off the mounting z (an arm on an inclined base) and a
    # tilted bearing: every axis component of the statics enters here
    g = (1.3, -0.8, -9.6)
    model = puma()
    gm = GravityModel(model, _puma_links(), payload=(PAYLOAD, model.shapes[-1][:3, 3]), gravity=g)
    ref = pin.buildModelFromXML(_puma_urdf())
    ref.gravity = pin.Motion(np.r_[g, 0.0, 0.0, 0.0])
    data = ref.createData()
    rng = np.random.default_rng(12)
    q = rng.uniform(-np.pi, np.pi, (100, 6))
    tilt = rng.uniform(-0.05, 0.05, (100, 2))
    want = np.array([pin.computeGeneralizedGravity(ref, data, np.r_[t, qq])
                     for t, qq in zip(tilt, q)])
    np.testing.assert_allclose(gm.generalized_gravity(q, tilt), want, rtol=0, atol=ATOL_PIN)
