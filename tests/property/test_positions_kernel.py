"""The hot path `positions(q (P, n), deltas (S, n_params)) -> (S, P, 3)`.

- equal to `tool_position` for every (robot, pose) pair;
- bit-identical whether the S robots go in one call or in chunks of 1, 7
  or 64 (a robot's result must not depend on who shares its call: the
  Monte Carlo result may not depend on workers or chunk size);
- seeded hypothesis properties of the error model: zero δ ⇒ nominal, δ on
  the tool translation t moves the tool point by R_tool·t, a base δγ is a
  zero offset of joint 1 (a z axis), a tool rotation does not move the point.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model_zoo import BASE, MODELS, PI, TOOL, random_deltas, random_q  # noqa: F401
from tolerance.kinematics import KinematicModel
from tolerance.transforms import pose_from_xyz_rpy

ROOT = Path(__file__).resolve().parents[2]
URDF_DIR = ROOT / "tests" / "data" / "urdf"
# positions() runs the chain backwards as affine maps of a 3-vector,
# tool_position() multiplies 4×4 matrices forwards: different rounding of
# values ≤ ~2 m over ≤ 20 factors, a few 1e-16 each.
ORDER_ATOL = 1e-13

_CACHE = {}


def model_named(name):
    if name not in _CACHE:
        _CACHE[name] = MODELS[name]()
    return _CACHE[name]



@pytest.mark.parametrize("name", sorted(MODELS))
def test_positions_equal_tool_position_for_all_pairs(name):
    model = model_named(name)
    rng = np.random.default_rng([6, len(name), sum(map(ord, name))])
    q = random_q(model, rng, 25)
    d = random_deltas(model, rng, 30)
    d[::5] *= 10.0                                          # some far from nominal
    p = model.positions(q, d)
    assert p.shape == (30, 25, 3)
    np.testing.assert_allclose(p, model.tool_position(q[None], d[:, None]),
                               rtol=0, atol=ORDER_ATOL)
    np.testing.assert_allclose(model.positions(q, np.zeros(model.n_params))[0],
                               model.tool_position(q), rtol=0, atol=ORDER_ATOL)


@pytest.mark.parametrize("name", ["arm6", "mixed_chain", "prismatic-mdh", "arm7"])
def test_positions_are_chunk_invariant(name):
    model = model_named(name)
    rng = np.random.default_rng([7, len(name)])
    q = random_q(model, rng, 40)
    d = random_deltas(model, rng, 150)
    whole = model.positions(q, d)
    for chunk in (1, 7, 64):
        parts = np.concatenate([model.positions(q, d[i:i + chunk])
                                for i in range(0, len(d), chunk)])
        np.testing.assert_array_equal(parts, whole, err_msg=f"chunks of {chunk}")
    # the poses in chunks too
    parts = np.concatenate([model.positions(q[i:i + 7], d) for i in range(0, len(q), 7)], axis=1)
    np.testing.assert_array_equal(parts, whole, err_msg="pose chunks of 7")
    # one robot as a 1-D δ, and the robots in reverse order
    np.testing.assert_array_equal(model.positions(q, d[17])[0], whole[17])
    np.testing.assert_array_equal(model.positions(q, d[::-1])[::-1], whole)


def test_positions_chunk_invariant_at_a_full_rng_block():
    """4096 robots (one RNG block of STYLE.md §5) at once or in chunks of 64."""
    model = model_named("arm6")
    rng = np.random.default_rng(9)
    q = random_q(model, rng, 16)
    d = random_deltas(model, rng, 4096)
    parts = np.concatenate([model.positions(q, d[i:i + 64]) for i in range(0, len(d), 64)])
    np.testing.assert_array_equal(parts, model.positions(q, d))


def test_positions_accept_a_single_pose():
    model = model_named("arm6")
    rng = np.random.default_rng(8)
    q = random_q(model, rng, 1)
    d = random_deltas(model, rng, 3)
    np.testing.assert_array_equal(model.positions(q[0], d), model.positions(q, d))


# -- hypothesis: seeded, reproducible (derandomize) ---------------------------
NAMES = st.sampled_from(sorted(MODELS))
SEEDS = st.integers(0, 2**32 - 1)
PROPS = settings(max_examples=60, deadline=None, derandomize=True)


@PROPS
@given(name=NAMES, seed=SEEDS)
def test_zero_deltas_give_the_nominal_robot(name, seed):
    model = model_named(name)
    rng = np.random.default_rng(seed)
    q = random_q(model, rng, 5)
    zero = np.zeros(model.n_params)
    # E(0) is exactly the identity, so the products are exactly the nominal ones.
    np.testing.assert_array_equal(model.tool_pose(q, zero), model.tool_pose(q))
    np.testing.assert_array_equal(model.error_jacobian(q, zero), model.error_jacobian(q))
    np.testing.assert_allclose(model.positions(q, np.zeros((3, model.n_params))),
                               np.broadcast_to(model.tool_position(q), (3, 5, 3)),
                               rtol=0, atol=ORDER_ATOL)


@PROPS
@given(name=NAMES, seed=SEEDS, t=st.tuples(*[st.floats(-0.01, 0.01)] * 3))
def test_tool_translation_moves_the_tool_point_by_R_tool_t(name, seed, t):
    """As_n·E(δ_n) with δ_n = (0, 0, 0, t): p' = p + R_base_tool·t at every q,
    whatever the errors of the other transforms are. (With a tool rotation
    error too, Trans(t) acts before it: R would be that of As_n's end.)"""
    model = model_named(name)
    rng = np.random.default_rng(seed)
    q = random_q(model, rng, 4)
    d = random_deltas(model, rng, 1)[0]
    d[-6:] = 0.0
    d_t = d.copy()
    d_t[-3:] += t
    T = model.tool_pose(q, d)
    dp = model.tool_position(q, d_t) - T[:, :3, 3]
    np.testing.assert_allclose(dp, T[:, :3, :3] @ np.asarray(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(model.positions(q, d_t)[0] - model.positions(q, d)[0],
                               T[:, :3, :3] @ np.asarray(t), rtol=0, atol=ORDER_ATOL)


@PROPS
@given(name=NAMES, seed=SEEDS, w=st.tuples(*[st.floats(-0.05, 0.05)] * 3))
def test_tool_rotation_does_not_move_the_tool_point(name, seed, w):
    model = model_named(name)
    rng = np.random.default_rng(seed)
    q = random_q(model, rng, 4)
    d = random_deltas(model, rng, 1)[0]
    d_w = d.copy()
    d_w[-6:-3] = w
    np.testing.assert_allclose(model.tool_position(q, d_w), model.tool_position(q, d),
                               rtol=0, atol=1e-15)


@PROPS
@given(name=st.sampled_from(["puma560-dh", "ur5-dh", "prismatic-mdh", "shape"]),
       seed=SEEDS, eps=st.floats(-0.05, 0.05))
def test_base_dgamma_is_a_zero_offset_of_joint_1(name, seed, eps):
    """DH/MDH/shape models have joint 1 about the z axis of As_0's end, and
    E_0 acts there: base.dgamma = ε is the same robot as q_1 + ε (the encoder
    zero offset of DOMAIN.md §2)."""
    model = model_named(name)
    assert model.joint_types[0] != "prismatic" and np.allclose(model.axes[0], [0, 0, 1])
    rng = np.random.default_rng(seed)
    q = random_q(model, rng, 4)
    d = np.zeros(model.n_params)
    d[model.param_names.index("base.dgamma")] = eps
    q_shift = q.copy()
    q_shift[:, 0] += eps
    np.testing.assert_allclose(model.tool_pose(q, d), model.tool_pose(q_shift),
                               rtol=0, atol=1e-14)


@PROPS
@given(seed=SEEDS, chunk=st.integers(1, 40))
def test_positions_chunk_invariance_any_chunk(seed, chunk):
    model = model_named("mixed_chain")
    rng = np.random.default_rng(seed)
    q = random_q(model, rng, 6)
    d = random_deltas(model, rng, 41)
    parts = np.concatenate([model.positions(q, d[i:i + chunk]) for i in range(0, 41, chunk)])
    np.testing.assert_array_equal(parts, model.positions(q, d))
