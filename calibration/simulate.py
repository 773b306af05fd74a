"""Simulated measurements of a "true" robot (DOMAIN.md §5, the seed's flow).

One measurement at a commanded configuration ``q_cmd``:

1. the controller reports ``q_read = q_cmd`` (the reading *is* the command);
2. the motor is really at ``q_motor = q_read + e``, e the encoder
   quantisation error, uniform on ±res/2 per joint (σ = res/√12);
3. the compliant drives let the links lag, ``q_link = q_motor − φ(g(q_link))``,
   and the base bearing tilts the arm by ``t = −M/k_b`` (the encoder sits on
   the motor and does not see either; see :mod:`tolerance.compliance`);
4. the tool pose is the exact forward kinematics with the true errors δ at
   ``q_link``, tilted about the mounting origin:
   ``T_base_tool = Rx(t_x)·Ry(t_y)·As_0·E(δ_0)·J_1(q_link,1)·…``;
5. it is expressed in the instrument frame, ``T_instr_tool = T_instr_base·T_base_tool``,
   and the instrument adds noise: ``p + n_p`` with n_p ~ N(0, σ_p²) per axis,
   ``exp([n_o]×)·R`` with n_o ~ N(0, σ_o²) per axis (instrument frame).

Every effect is switched off by None or 0. Randomness comes from the one
``rng`` passed in, consumed in a fixed order whatever is switched on — the
encoder draws ``rng.random((m, n))``, then ``rng.standard_normal((m, 3))`` for
the position noise, then (``measure="pose"`` only) ``rng.standard_normal((m, 3))``
for the orientation noise — so that switching one effect off leaves the draws
of the others unchanged (common random numbers between studies). Callers use
``block_rng(seed, Stream.NOISE, block)`` for a measurement campaign, and
``block_rng(seed, Stream.ENCODER, block)`` for :func:`true_positions` on
validation poses; the true robot's masses come from ``Stream.MASSES``
(:func:`tolerance.compliance.perturb_masses`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation

from tolerance.transforms import homogeneous, rot_x, rot_y

from tolerance.compliance import ComplianceModel, encoder_resolution as encoder_resolution  # noqa: F401
from .identify import tool_poses

__all__ = ["Measurements", "MeasurementSettings", "simulate_measurements", "true_positions",
           "true_poses", "draw_encoder_errors", "encoder_resolution", "MEASURES"]

MEASURES = ("position", "pose")


# -- validation helpers ---------------------------------------------------------
def _per_joint(values, n, what):
    """None | scalar | (n,) with None entries → (n,) float ≥ 0 (0 = off)."""
    if values is None:
        return np.zeros(n)
    if np.ndim(values) == 0:
        values = [values] * n
    values = list(values)
    if len(values) != n:
        raise ValueError(f"{what} needs one entry per joint ({n}), got {len(values)}")
    out = np.array([0.0 if v is None else float(v) for v in values])
    if not np.all(np.isfinite(out)) or np.any(out < 0.0):
        raise ValueError(f"{what} entries must be ≥ 0 (or None = off), got {values!r}")
    return out


def _per_axis(value, what):
    v = np.asarray(0.0 if value is None else value, dtype=float)
    v = np.broadcast_to(v, (3,)) if v.ndim <= 1 and v.size in (1, 3) else None
    if v is None or not np.all(np.isfinite(v)) or np.any(v < 0.0):
        raise ValueError(f"{what} must be a σ ≥ 0 or three of them (x, y, z), got {value!r}")
    return v.copy()


def _rigid(T, what):
    if T is None:
        return np.eye(4)
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be a 4×4 homogeneous transform, got shape {T.shape}")
    R = T[:3, :3]
    if (not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0
            or not np.allclose(T[3], [0, 0, 0, 1])):
        raise ValueError(f"{what} must be a rigid transform (orthonormal R, det +1, last "
                         f"row 0 0 0 1)")
    return T.copy()


def _check_inputs(model, true_deltas, q, compliance, q_name):
    deltas = np.asarray(true_deltas, dtype=float)
    if deltas.shape != (model.n_params,):
        raise ValueError(f"true_deltas must have shape ({model.n_params},), got {deltas.shape}")
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.n_joints:
        raise ValueError(f"{q_name} must have shape (m, {model.n_joints}), got {q.shape}")
    if compliance is not None:
        if not isinstance(compliance, ComplianceModel):
            raise ValueError(f"compliance must be a ComplianceModel or None, got "
                             f"{type(compliance).__name__}")
        if compliance.n_joints != model.n_joints:
            raise ValueError(f"compliance describes {compliance.n_joints} joints, the model "
                             f"has {model.n_joints}")
    return deltas, q


def _check_errors(encoder_errors, shape):
    e = np.asarray(encoder_errors, dtype=float)
    if e.shape != shape:
        raise ValueError(f"encoder_errors must have shape {shape}, got {e.shape}")
    return e


def _rng(rng):
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator (keyword), got "
                         f"{type(rng).__name__}")
    return rng


# -- pieces -----------------------------------------------------------------------
def draw_encoder_errors(resolution, shape, *, rng):
    """Quantisation errors, uniform on ±res/2 per joint, shape (m, n) [rad | m].

    resolution : (n,) [rad | m], 0 = no quantisation on that joint
    shape : (m, n)
    rng : numpy.random.Generator; draws ``rng.random(shape)`` (also for
        joints without quantisation, so the draws do not depend on which are on)

    >>> e = draw_encoder_errors([1e-3, 0.0], (4, 2), rng=np.random.default_rng(0))
    >>> bool(np.all(np.abs(e[:, 0]) <= 5e-4)), bool(np.all(e[:, 1] == 0))
    (True, True)
    """
    res = np.asarray(resolution, dtype=float)
    u = _rng(rng).random(tuple(shape))
    return (u - 0.5) * res


def true_poses(model, true_deltas, q_read, *, compliance=None, encoder_errors=None):
    """Noise-free tool poses of the true robot in its mounting frame.

    model : KinematicModel (the chain; the true geometry is As_i·E(δ_i))
    true_deltas : (n_params,) [rad, m]
    q_read : (m, n) joint readings [rad, m]
    compliance : ComplianceModel of the true robot or None (rigid)
    encoder_errors : (m, n) motor position − reading [rad, m] or None (exact)
    Returns (T_base_tool (m, 4, 4), q_link (m, n), tilt (m, 2)).
    """
    deltas, q_read = _check_inputs(model, true_deltas, q_read, compliance, "q_read")
    q_motor = q_read if encoder_errors is None else \
        q_read + _check_errors(encoder_errors, q_read.shape)
    if compliance is None or compliance.is_rigid:
        q_link, tilt = q_motor.copy(), np.zeros((q_read.shape[0], 2))
    else:
        d = compliance.deflect(q_motor)
        q_link, tilt = d.q_link, d.tilt
    R, p = tool_poses(model, q_link, deltas)          # the compiled chain: 10× tool_pose
    T = np.zeros((q_link.shape[0], 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R[0], p[0], 1.0
    if np.any(tilt != 0.0):
        T = homogeneous(rot_x(tilt[:, 0]) @ rot_y(tilt[:, 1]), np.zeros(3)) @ T
    return T, q_link, tilt


def true_positions(model, true_deltas, q_read, *, compliance=None, encoder_errors=None,
                   encoder_resolution=None, rng=None):
    """Tool positions of the true robot in its mounting frame (no instrument), (m, 3) [m].

    For validating a calibration against the true robot: quantisation and
    compliance included, instrument noise and frame not. Quantisation comes
    either from ``encoder_errors`` (m, n) or, if only ``encoder_resolution``
    is given, from a fresh draw ``draw_encoder_errors(res, (m, n), rng=rng)``
    (rng from ``Stream.ENCODER``, its own stream).

    >>> from tolerance.kinematics import KinematicModel
    >>> m = KinematicModel.from_dh([0.5, 0.0], [0.3, 0.2], [0.0, 0.0])
    >>> true_positions(m, np.zeros(m.n_params), [[0.0, np.pi / 2]]).round(12)
    array([[0.3, 0.2, 0.5]])
    """
    if encoder_errors is None and encoder_resolution is not None:
        res = _per_joint(encoder_resolution, model.n_joints, "encoder_resolution")
        if np.any(res > 0.0):
            q = np.asarray(q_read, dtype=float)
            encoder_errors = draw_encoder_errors(res, q.shape, rng=rng)
    T, _, _ = true_poses(model, true_deltas, q_read, compliance=compliance,
                         encoder_errors=encoder_errors)
    return T[:, :3, 3]


# -- results ------------------------------------------------------------------------
@dataclass(frozen=True)
class MeasurementSettings:
    """What a measurement campaign simulated (0 = effect off)."""
    measure: str                       # "position" | "pose"
    encoder_resolution: np.ndarray     # (n,) [rad | m]
    compliance: bool                   # drives/bearing deflect under gravity
    noise_position: np.ndarray         # (3,) σ per instrument axis [m]
    noise_orientation: np.ndarray      # (3,) σ per instrument axis [rad]
    T_instrument_base: np.ndarray      # (4, 4) mounting frame in the instrument frame


@dataclass(frozen=True)
class Measurements:
    """Simulated measurements of m configurations.

    q_read : (m, n)               what the controller reports [rad, m]
    positions : (m, 3)            measured tool points, instrument frame [m]
    rotations : (m, 3, 3) | None  measured tool orientations, instrument frame
    true_positions : (m, 3)       the same without instrument noise, instrument frame [m]
    true_rotations : (m, 3, 3) | None
    true_positions_base : (m, 3)  noise-free tool points, mounting frame [m]
    q_link : (m, n)               actual link angles [rad, m]
    tilt : (m, 2)                 bearing tilt (t_x, t_y) [rad]
    encoder_errors : (m, n)       motor position − reading [rad, m]
    settings : MeasurementSettings
    """
    q_read: np.ndarray
    positions: np.ndarray
    rotations: Optional[np.ndarray]
    true_positions: np.ndarray
    true_rotations: Optional[np.ndarray]
    true_positions_base: np.ndarray
    q_link: np.ndarray
    tilt: np.ndarray
    encoder_errors: np.ndarray
    settings: MeasurementSettings

    @property
    def n_configurations(self) -> int:
        return int(self.q_read.shape[0])

    def to_frame(self):
        """Measured points and joint readings as a table (mm, rad in the column names)."""
        import pandas as pd
        cols = {f"q{j + 1}_rad": self.q_read[:, j] for j in range(self.q_read.shape[1])}
        cols.update({f"{a}_mm": self.positions[:, k] * 1e3 for k, a in enumerate("xyz")})
        return pd.DataFrame(cols)


# -- the campaign -----------------------------------------------------------------------
def simulate_measurements(model, true_deltas, q_cmd, *, encoder_resolution=None,
                          encoder_errors=None, compliance=None, measure="position",
                          noise_position=0.0, noise_orientation=0.0,
                          T_instrument_base=None, rng=None) -> Measurements:
    """Measure the true robot at commanded configurations (module docstring).

    Parameters
    ----------
    model : KinematicModel
    true_deltas : (n_params,)  the true robot's errors δ [rad, m]
    q_cmd : (m, n)  commanded configurations = the controller's readings
    encoder_resolution : None | float | (n,) with None entries
        Quantum per joint [rad | m] (see :func:`encoder_resolution`); None/0 off.
    encoder_errors : (m, n) or None
        Use these quantisation errors instead of drawing them (the draw from
        ``rng`` is still consumed so that the noise draws do not change).
    compliance : ComplianceModel | None   of the TRUE robot (masses may differ)
    measure : "position" | "pose"
    noise_position : σ [m], scalar or per instrument axis (3,)
    noise_orientation : σ [rad], scalar or per axis (3,); "pose" only
    T_instrument_base : (4, 4)  mounting frame in the instrument frame (identity)
    rng : numpy.random.Generator, keyword
        Needed unless every random effect is off; use
        ``block_rng(seed, Stream.NOISE, block)``.

    Returns
    -------
    Measurements

    >>> from tolerance.kinematics import KinematicModel
    >>> m = KinematicModel.from_dh([0.5, 0.0], [0.3, 0.2], [0.0, 0.0])
    >>> meas = simulate_measurements(m, np.zeros(m.n_params), np.zeros((2, 2)),
    ...                              noise_position=1e-4, rng=np.random.default_rng(0))
    >>> bool(np.all(np.abs(meas.positions - meas.true_positions) < 1e-3))
    True
    """
    deltas, q_read = _check_inputs(model, true_deltas, q_cmd, compliance, "q_cmd")
    m, n = q_read.shape
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}, got {measure!r}")
    res = _per_joint(encoder_resolution, n, "encoder_resolution")
    sp = _per_axis(noise_position, "noise_position")
    so = _per_axis(noise_orientation, "noise_orientation")
    if measure == "position" and np.any(so > 0.0):
        raise ValueError("noise_orientation applies to measure='pose' only; set it to 0 "
                         "for position measurements")
    T_ib = _rigid(T_instrument_base, "T_instrument_base")
    random_on = ((np.any(res > 0.0) and encoder_errors is None) or np.any(sp > 0.0)
                 or np.any(so > 0.0))
    if rng is None and random_on:
        raise ValueError("rng (a numpy.random.Generator, keyword) is needed for encoder "
                         "quantisation and instrument noise")

    # Fixed draw order: encoder, position noise, orientation noise.
    if rng is not None:
        u_enc = draw_encoder_errors(res, (m, n), rng=rng)
        n_pos = rng.standard_normal((m, 3))
        n_rot = rng.standard_normal((m, 3)) if measure == "pose" else None
    else:
        u_enc, n_pos, n_rot = np.zeros((m, n)), np.zeros((m, 3)), np.zeros((m, 3))
    e = u_enc if encoder_errors is None else _check_errors(encoder_errors, (m, n))

    T_base, q_link, tilt = true_poses(model, deltas, q_read, compliance=compliance,
                                      encoder_errors=e)
    T_inst = T_ib @ T_base
    p_true = T_inst[:, :3, 3]
    positions = p_true + n_pos * sp if np.any(sp > 0.0) else p_true.copy()
    rotations = true_rotations = None
    if measure == "pose":
        true_rotations = T_inst[:, :3, :3]
        if np.any(so > 0.0):
            rotations = Rotation.from_rotvec(n_rot * so).as_matrix() @ true_rotations
        else:
            rotations = true_rotations.copy()
    settings = MeasurementSettings(
        measure=measure, encoder_resolution=res,
        compliance=compliance is not None and not compliance.is_rigid,
        noise_position=sp, noise_orientation=so, T_instrument_base=T_ib)
    return Measurements(q_read=q_read.copy(), positions=positions, rotations=rotations,
                        true_positions=p_true, true_rotations=true_rotations,
                        true_positions_base=T_base[:, :3, 3], q_link=q_link, tilt=tilt,
                        encoder_errors=e, settings=settings)
