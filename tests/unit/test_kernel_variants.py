"""One compiled chain variant per run: the nominal positions of robots run
with drive effects go through the effects' variant with an identity tilt and
zero quanta, and must be bit for bit what the variant without effects gives
(then zero errors still give exactly zero); the serial kernels spread over
threads give the same bits whatever the number of threads."""
import numpy as np
import pytest

from helpers import uniform_tolerances
from tolerance import jit
from tolerance.kernels import GROUP, HAVE_NUMBA, ChainKernel, JointEffects
from tolerance.kinematics import KinematicModel
from tolerance.sampling import draw_inputs, workspace_poses
from tolerance.transforms import rot_x, rot_y

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")


def rpr_model():
    """A prismatic joint between unaligned revolute ones, base and tool offsets."""
    rng = np.random.default_rng(4)
    shapes = np.array([np.eye(4)] * 4)
    for T in shapes:
        T[:3, 3] = rng.uniform(-0.4, 0.4, 3)
    return KinematicModel(shapes, ["revolute", "prismatic", "revolute"],
                          [[0, 0, 1], [0.6, 0, 0.8], [0, -1, 0]], offsets=[0.1, 0.02, -0.3],
                          limits=[(-3, 3), (-0.2, 0.2), (-2, 2)])


@needs_numba
def test_nominal_through_the_effects_variant_is_the_plain_variant():
    m = rpr_model()
    q = workspace_poses(m.limits, 37, "random", seed=5)
    P = q.shape[0]
    kern = ChainKernel(m, backend="numba")
    C = kern.coefficients(np.zeros((1, m.n_params)), reuse=False)
    pose = kern.pose_data(q)
    plain = kern._run(C, pose, np.zeros((P, 3)), 1, "none", False, None, 0)
    both = kern._run(C, pose, np.zeros((P, 3)), 1, "none", False, None, 0,
                     variant=(True, (0, 1, 2)))
    tilt_only = kern._run(C, pose, np.zeros((P, 3)), 1, "none", False, None, 0,
                          variant=(True, ()))
    assert np.array_equal(plain.s1, both.s1) and np.array_equal(plain.s1, tilt_only.s1)
    # and the numpy reference's nominal tool points, to rounding
    np.testing.assert_allclose(plain.s1[0], m.tool_position(q), rtol=0, atol=1e-15)


@needs_numba
def test_zero_errors_and_no_effect_give_exactly_zero_with_the_effects_variant():
    m = rpr_model()
    q = workspace_poses(m.limits, 20, "random", seed=6)
    P = q.shape[0]
    # effects that leave the robot where it is: no deflection, identity tilt,
    # quanta too small to move a joint's reading (1e-300 rad)
    eff = JointEffects(q.copy(), np.broadcast_to(np.eye(3), (P, 3, 3)).copy(),
                       np.array([1e-300, 0.0, 1e-300]), key=9)
    st = ChainKernel(m, backend="numba").evaluate(q, np.zeros((40, m.n_params)), "max",
                                                 want_norms=True, effects=eff)
    assert np.all(st.norms == 0.0) and np.all(st.metric == 0.0)


@needs_numba
@pytest.mark.parametrize("threads", [1, 3])
def test_same_bits_whatever_the_threads(monkeypatch, threads):
    m = rpr_model()
    tol = uniform_tolerances(m, length=2e-4, angle=2e-3)
    q = workspace_poses(m.limits, 15, "random", seed=7)
    P = q.shape[0]
    S = 3 * GROUP + 17
    d = tol.to_deltas(draw_inputs(tol, seed=3, start=0, stop=S))
    tilt = rot_x(np.linspace(-1e-4, 1e-4, P)) @ rot_y(np.linspace(2e-4, 0, P))
    eff = JointEffects(q + 1e-4, tilt, np.array([2e-5, 0.0, 3e-5]), key=11)
    runs = []
    for k in (1, threads):
        monkeypatch.setattr(jit, "threads", lambda k=k: k)
        st = ChainKernel(m, backend="numba").evaluate(q, d, "rms", want_norms=True,
                                                     effects=eff, robot0=5)
        runs.append(st)
    for f in ("metric", "norms", "s1", "s2", "s4", "mx"):
        assert np.array_equal(getattr(runs[0], f), getattr(runs[1], f)), f
    # and the numpy backend, to rounding
    ref = ChainKernel(m, backend="numpy").evaluate(q, d, "rms", want_norms=True, effects=eff,
                                                   robot0=5)
    np.testing.assert_allclose(runs[0].norms, ref.norms, rtol=0, atol=1e-14)


def test_chunks_asking_for_a_new_kernel_at_once_get_it(tmp_path, monkeypatch):
    """On a cold cache the chunks of the first pose set ask for the
    generated kernel from several threads at once: every one gets the
    written-out kernel (none falls back to the generic one, which is another
    compile and another rounding), and no temporary file is left."""
    import threading
    from tolerance import kernelgen
    monkeypatch.setenv("TOLERANCE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(kernelgen, "_LOADED", {})
    got, start = [], threading.Barrier(8)

    def ask():
        start.wait()
        got.append(kernelgen.specialised_kernel("RPRR", 8, 64, True, (0, 2)))
    threads = [threading.Thread(target=ask) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 8 and got[0] is not None and all(g is got[0] for g in got)
    files = sorted(p.name for p in tmp_path.rglob("*") if p.is_file())
    assert len(files) == 1 and files[0].endswith(".py"), files
