"""The fast kernel against the reference model (tool_position / error model)."""
import numpy as np
import pytest

from helpers import DEG, PUMA_A, PUMA_ALPHA, PUMA_D, puma, uniform_tolerances
from tolerance.kernels import HAVE_NUMBA, ChainKernel
from tolerance.kinematics import KinematicModel
from tolerance.propagate import propagate
from tolerance.sampling import draw_inputs, workspace_poses

BACKENDS = ["numpy"] + (["numba"] if HAVE_NUMBA else [])


def odd_model():
    """General axes (−y, unaligned, −z), a prismatic joint, base and tool offsets."""
    shapes = np.array([np.eye(4)] * 6)
    rng = np.random.default_rng(8)
    for T in shapes:
        T[:3, 3] = rng.uniform(-0.3, 0.3, 3)
    axes = [[0, 0, 1], [0, -1, 0], [0.6, 0, 0.8], [0, 0, -1], [1, 0, 0]]
    types = ["revolute", "revolute", "prismatic", "continuous", "revolute"]
    return KinematicModel(shapes, types, axes, offsets=[0.1, -0.2, 0.05, 0.3, 0.0],
                          limits=[(-3, 3), (-2, 2), (-0.2, 0.2), (-np.pi, np.pi), (-3, 3)])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("make", [puma, odd_model])
def test_kernel_errors_equal_reference_model(backend, make):
    m = make()
    tol = uniform_tolerances(m, length=2e-4, angle=2e-3)
    q = workspace_poses(m.limits, 40, "random", seed=2)
    d = tol.to_deltas(draw_inputs(tol, seed=3, start=0, stop=300))
    ref = np.linalg.norm(m.tool_position(q[None], d[:, None]) - m.tool_position(q), axis=-1)
    st = ChainKernel(m, backend=backend).evaluate(q, d, "max", want_norms=True)
    # different but exact factorisations: agreement to rounding (~1e-16 m)
    np.testing.assert_allclose(st.norms, ref, rtol=0, atol=2e-15)
    np.testing.assert_allclose(st.metric, ref.max(1), rtol=0, atol=2e-15)
    np.testing.assert_allclose(st.s2.sum(0), (ref**2).sum(0), rtol=1e-12)
    np.testing.assert_allclose(st.mx.max(0), ref.max(0), rtol=0, atol=2e-15)


@pytest.mark.parametrize("backend", BACKENDS)
def test_kernel_positions_equal_model_positions(backend):
    m = odd_model()
    tol = uniform_tolerances(m, length=1e-3, angle=1e-2)
    q = workspace_poses(m.limits, 17, "random", seed=2)
    d = tol.to_deltas(draw_inputs(tol, seed=3, start=0, stop=50))
    np.testing.assert_allclose(ChainKernel(m, backend=backend).positions(q, d),
                               m.positions(q, d), rtol=0, atol=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("metric", ["max", "rms", "p95"])
def test_backend_results_do_not_depend_on_chunks(backend, metric):
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 24, "sobol", seed=1)
    kw = dict(samples=1100, seed=4, metric=metric, accuracy=3e-4, backend=backend)
    a = propagate(m, tol, q, chunk=256, **kw)
    b = propagate(m, tol, q, chunk=2048, **kw)
    np.testing.assert_array_equal(a.metric_per_robot, b.metric_per_robot)
    np.testing.assert_array_equal(a.pose_map.mean_square, b.pose_map.mean_square)
    np.testing.assert_array_equal(a.pose_map.max, b.pose_map.max)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_numba_and_numpy_agree_to_rounding():
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 32, "sobol", seed=1)
    kw = dict(samples=600, seed=4, metric="rms", accuracy=3e-4)
    a = propagate(m, tol, q, backend="numpy", **kw)
    b = propagate(m, tol, q, backend="numba", **kw)
    np.testing.assert_allclose(a.metric_per_robot, b.metric_per_robot, rtol=1e-12)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("make", [puma, odd_model])
def test_generated_kernel_equals_generic_kernel(make):
    m = make()
    tol = uniform_tolerances(m, length=2e-4, angle=2e-3)
    q = workspace_poses(m.limits, 30, "random", seed=5)
    d = tol.to_deltas(draw_inputs(tol, seed=6, start=0, stop=700))
    a = ChainKernel(m, specialise=True).evaluate(q, d, "rms", want_norms=True)
    b = ChainKernel(m, specialise=False).evaluate(q, d, "rms", want_norms=True)
    np.testing.assert_allclose(a.norms, b.norms, rtol=0, atol=1e-16)
    np.testing.assert_allclose(a.metric, b.metric, rtol=0, atol=1e-16)


def test_linear_method_used_when_accurate_and_refused_when_not():
    m = puma()
    q = workspace_poses(m.limits, 20, "sobol", seed=1)
    small = uniform_tolerances(m, length=1e-6, angle=1e-6)
    r = propagate(m, small, q, samples=2000, seed=1, accuracy=1e-5, method="linear")
    assert r.extras["method"] == "linear"
    assert r.extras["linear_check"]["max_relative_error"] < 1e-4
    exact = propagate(m, small, q, samples=2000, seed=1, accuracy=1e-5)
    np.testing.assert_allclose(r.metric_per_robot, exact.metric_per_robot, rtol=1e-4)
    # ±0.2 rad (11°): far from linear (population figures off by ~1.6 %), so
    # the exact model must run
    big = uniform_tolerances(m, length=1e-2, angle=0.2)
    r = propagate(m, big, q, samples=2000, seed=1, accuracy=1e-2, method="linear")
    assert r.extras["method"] == "exact" and r.extras["linear_check"]["fell_back_to_exact"]
    ex = propagate(m, big, q, samples=2000, seed=1, accuracy=1e-2)
    np.testing.assert_array_equal(r.metric_per_robot, ex.metric_per_robot)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("make", [puma, odd_model])
def test_kernel_with_deflection_tilt_and_quantisation_equals_direct_fk(backend, make):
    from tolerance.kernelgen import quantisation_errors, quantisation_key
    from tolerance.kernels import JointEffects
    from tolerance.transforms import rot_x, rot_y
    m = make()
    tol = uniform_tolerances(m, length=2e-4, angle=2e-3)
    q = workspace_poses(m.limits, 20, "random", seed=2)
    rng = np.random.default_rng(5)
    q_act = q - rng.uniform(0, 1e-3, q.shape)                 # a deflection per pose
    tilt = rot_x(rng.uniform(-1e-4, 1e-4, 20)) @ rot_y(rng.uniform(-1e-4, 1e-4, 20))
    res = np.zeros(m.n_joints)
    res[:2] = 2 * np.pi / 250000
    res[2] = 1e-5 if m.prismatic[2] else 2 * np.pi / 250000
    eff = JointEffects(q_act, tilt, res, int(quantisation_key(3, 3)))
    d = tol.to_deltas(draw_inputs(tol, seed=3, start=0, stop=300))
    st = ChainKernel(m, backend=backend).evaluate(q, d, "max", want_norms=True, effects=eff,
                                                   robot0=1000)
    e = quantisation_errors(eff.key, 1000 + np.arange(300), 20, m.n_joints, res)
    assert np.all(np.abs(e) <= res / 2) and np.abs(e[..., 0]).max() > res[0] / 4
    p_true = np.einsum("pij,spj->spi", tilt, m.tool_position(q_act[None] + e, d[:, None]))
    ref = np.linalg.norm(p_true - m.tool_position(q), axis=-1)
    np.testing.assert_allclose(st.norms, ref, rtol=0, atol=3e-15)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_quantisation_draws_do_not_depend_on_chunks():
    from tolerance.kernelgen import quantisation_key
    from tolerance.kernels import JointEffects
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 16, "sobol", seed=1)
    eff = JointEffects(q, None, np.full(6, 2 * np.pi / 250000), int(quantisation_key(1, 3)))
    kw = dict(samples=700, seed=4, metric="max", accuracy=3e-4, effects=eff)
    a = propagate(m, tol, q, chunk=256, **kw)
    b = propagate(m, tol, q, chunk=4096, **kw)
    np.testing.assert_array_equal(a.metric_per_robot, b.metric_per_robot)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_thread_count_does_not_change_results():
    import numba
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 24, "sobol", seed=1)
    kw = dict(samples=1500, seed=8, metric="rms", accuracy=3e-4)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = propagate(m, tol, q, **kw)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        b = propagate(m, tol, q, **kw)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(a.metric_per_robot, b.metric_per_robot)
    np.testing.assert_array_equal(a.pose_map.mean_square, b.pose_map.mean_square)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_error_angle_sines_and_cosines_within_an_ulp_of_libm():
    from tolerance.kernels import _small_sincos_nb
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-1 / 64, 1 / 64, 200_000), rng.normal(0, 1e-4, 50_000),
                        rng.uniform(-4, 4, 5_000), [0.0, 1e-300, -1 / 64, 1 / 64]])
    c, s = np.empty_like(x), np.empty_like(x)
    _small_sincos_nb(x, c, s)
    ulp_s = np.abs(s - np.sin(x)) / np.spacing(np.maximum(np.abs(np.sin(x)), 1e-300))
    ulp_c = np.abs(c - np.cos(x)) / np.spacing(np.abs(np.cos(x)))
    assert ulp_s.max() <= 1.0 and ulp_c.max() <= 1.0


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("make", [puma, odd_model])
@pytest.mark.parametrize("with_effects", [False, True])
def test_a_poses_errors_do_not_depend_on_the_poses_beside_it(make, with_effects):
    """The generated kernel carries POSES poses through the chain together
    (the last block padded with copies of the last pose): every pose must
    give the bits it gives alone, and the metric and pose sums those of the
    poses evaluated one at a time (the padding counted nowhere)."""
    from tolerance.kernelgen import POSES, quantisation_key
    from tolerance.kernels import GROUP, JointEffects
    from tolerance.transforms import rot_x
    m = make()
    tol = uniform_tolerances(m, length=2e-4, angle=2e-3)
    P = 2 * POSES + 3                       # two full blocks and a padded one
    q = workspace_poses(m.limits, P, "random", seed=9)
    d = tol.to_deltas(draw_inputs(tol, seed=2, start=0, stop=GROUP + 40))
    kern = ChainKernel(m, backend="numba")

    def effects(rows):
        if not with_effects:
            return None
        res = np.where(m.prismatic, 1e-5, 2 * np.pi / 250000)
        tilt = rot_x(np.linspace(-1e-4, 1e-4, P))[rows]
        return JointEffects(q[rows] - 1e-4, tilt, res, int(quantisation_key(5, 3)))

    whole = kern.evaluate(q, d, "rms", want_norms=True, effects=effects(slice(None)))
    if with_effects:
        # quantisation is keyed by the pose's index in the call: against the
        # numpy backend (the same keys, arithmetic of its own) at rounding
        ref = ChainKernel(m, backend="numpy").evaluate(q, d, "rms", want_norms=True,
                                                       effects=effects(slice(None)))
        np.testing.assert_allclose(whole.norms, ref.norms, rtol=0, atol=3e-15)
        np.testing.assert_allclose(whole.metric, ref.metric, rtol=0, atol=3e-15)
        return
    alone = [kern.evaluate(q[p:p + 1], d, "max", want_norms=True) for p in range(P)]
    norms = np.concatenate([a.norms for a in alone], axis=1)
    assert np.array_equal(whole.norms, norms)
    assert np.array_equal(whole.mx, np.concatenate([a.mx for a in alone], axis=1))
    assert np.array_equal(whole.s2, np.concatenate([a.s2 for a in alone], axis=1))
    ref = np.sqrt(np.mean(norms ** 2, axis=1))
    np.testing.assert_allclose(whole.metric, ref, rtol=1e-14, atol=0)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("make", [puma, odd_model])
def test_robots_drawn_tile_by_tile_give_the_coefficients_of_their_deltas(make):
    """The fused draw (δ made tile by tile inside the coefficient pass) against
    δ from the numpy deviates, numpy's input map and to_deltas: a uniform input,
    a feature on two parameters, a parameter without tolerance, an untiled start."""
    from tolerance.deviates import normals, stream_key, uniforms
    from tolerance.sampling import UNIFORM_STREAM, RobotDraw, Stream
    from tolerance.tolerances import ToleranceInput
    m = make()
    p = m.param_names
    feats = (ToleranceInput("feat", "angle", "normal", -1e-4, 3e-4,
                            coefficients={p[1]: 1.0, p[7]: -0.5}, feature=True),
             ToleranceInput("slot", "length", "uniform", -2e-5, 6e-5,
                            coefficients={p[3]: 2.0}, feature=True))
    tol = uniform_tolerances(m, length=2e-4, angle=2e-3, features=feats)
    tol = type(tol)(tuple(i for i in tol.inputs if i.name != p[4]), tol.param_names)
    tol = type(tol)(tuple(i if i.name != p[5] else type(i)(i.name, i.kind, "uniform", -1e-4, 2e-4,
                                                           coefficients=i.coefficients)
                          for i in tol.inputs), tol.param_names)
    k = ChainKernel(m, backend="numba")
    draw = RobotDraw.of(tol, 7, Stream.ROBOTS)
    for start, stop in [(0, 70), (45, 301)]:
        n = tol.n_inputs
        z = normals(stream_key(7, int(Stream.ROBOTS)), start, stop, n, backend="numpy")
        u = uniforms(stream_key(7, int(Stream.ROBOTS) | UNIFORM_STREAM), start, stop, n,
                     backend="numpy")
        d = tol.to_deltas(tol.inputs_from_deviates(z, u))
        assert np.all(d[:, 4] == 0.0) and np.any(d[:, 5] > 1e-4)
        np.testing.assert_array_equal(k.drawn_coefficients(draw, start, stop),
                                      k.coefficients(d, reuse=False))


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("metric", ["max", "p95"])
def test_a_drawn_chunk_in_slices_equals_the_chunk_evaluated_whole(metric):
    """evaluate_drawn (robots drawn tile by tile, several cache-sized slices)
    against evaluate on the same robots' δ from draw_inputs, with deflection,
    tilt and encoder quantisation keyed by the global robot index."""
    from tolerance.kernelgen import quantisation_key
    from tolerance.kernels import JointEffects
    from tolerance.sampling import RobotDraw, Stream
    from tolerance.transforms import rot_x
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 9, "sobol", seed=1)
    tilt = np.stack([rot_x(1e-4 * (i + 1)) for i in range(9)])
    eff = JointEffects(q - 1e-4, tilt, np.full(6, 2 * np.pi / 250000), int(quantisation_key(1, 3)))
    k = ChainKernel(m, backend="numba")
    start, stop = 300, 2900                  # three slices, the last one partial
    d = tol.to_deltas(draw_inputs(tol, seed=6, start=start, stop=stop))
    a = k.evaluate_drawn(q, RobotDraw.of(tol, 6, Stream.ROBOTS), start, stop, metric,
                         want_norms=True, effects=eff)
    b = ChainKernel(m, backend="numba").evaluate(q, d, metric, want_norms=True, effects=eff,
                                                 robot0=start)
    for name in ("metric", "norms", "s1", "s2", "s4", "mx"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("metric", ["max", "rms", "p95"])
def test_a_drawn_chunk_in_a_worker_equals_the_chunk_evaluated_here(metric):
    """evaluate_drawn in a worker of the pool (the compiled passes called
    directly, as propagate's chunks run) against the same call in this
    thread (through `_run`), with and without deflection, tilt and encoder
    quantisation, a partial last tile."""
    from tolerance.jit import pool
    from tolerance.kernelgen import quantisation_key
    from tolerance.kernels import JointEffects
    from tolerance.sampling import RobotDraw, Stream
    from tolerance.transforms import rot_x
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 7, "sobol", seed=2)
    tilt = np.stack([rot_x(1e-4 * (i + 1)) for i in range(7)])
    eff = JointEffects(q - 1e-4, tilt, np.full(6, 2 * np.pi / 250000), int(quantisation_key(1, 3)))
    draw = RobotDraw.of(tol, 4, Stream.ROBOTS)
    for effects in (None, eff):
        k = ChainKernel(m, backend="numba")
        here = k.evaluate_drawn(q, draw, 512, 3001, metric, want_norms=True, effects=effects)
        there = pool().submit(k.evaluate_drawn, q, draw, 512, 3001, metric, want_norms=True,
                              effects=effects).result()
        for name in ("metric", "norms", "s1", "s2", "s4", "mx"):
            np.testing.assert_array_equal(getattr(there, name), getattr(here, name))
