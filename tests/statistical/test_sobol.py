"""Sobol and RBD-FAST indices against references from independent routes.

References never come from the code under test: the analytic linear share
from `model.error_jacobian` directly, the closed form of a quadratic form in
normal inputs (itself checked by Gauss–Hermite quadrature), and the
closed-form Ishigami indices.

Comparison band for Sobol: |estimate − reference| ≤ max(CI, 1e-6), CI the
reported 95 % bootstrap half-width. The floor is for inputs without a
first-order effect, whose CIs shrink to ~1e-11 (DOMAIN.md §4). No multiple
of the CI is used: SALib's bootstrap resamples the scrambled Sobol' rows as
if they were i.i.d., which ignores the variance reduction of the QMC design,
so these CIs are conservative — in trials (PUMA, 42 inputs, N = 1024, 6
seeds × 2 poses × normal/uniform, 1008 comparisons) none fell outside and
the largest |error|/CI was 0.94; Ishigami, N = 4096, 40 seeds: none of 240
outside, largest ratio 0.72. Where an output's CIs were only about
calibrated (the mean square), the band is widened by a stated Bonferroni
multiple instead (see that test).
"""
import numpy as np
import pytest
from numpy.polynomial.hermite_e import hermegauss
from SALib.test_functions import Ishigami

from helpers import puma, uniform_tolerances
from tolerance.sampling import workspace_poses
from tolerance.sensitivity import (Convergence, rbd_fast_indices, sobol_for_function,
                                   sobol_indices)
from tolerance.tolerances import ToleranceInput

pytestmark = pytest.mark.slow      # statistical tests (STYLE.md §8); ~20 s in all

MODEL = puma()
POSES = workspace_poses(MODEL.limits, 16, "sobol", seed=1)
FLOOR = 1e-6
BORE = ToleranceInput("bore", "angle", "normal", -2e-6, 2e-6,
                      coefficients={"link1.dalpha": 1.0, "link2.dalpha": -1.0}, feature=True)


def _tiny(distribution="normal", features=()):
    """±1e-6 m / ±1e-6 rad: second-order terms ~1e-6 of the first-order ones."""
    return uniform_tolerances(MODEL, length=1e-6, angle=1e-6, distribution=distribution,
                              features=features)


def _input_jacobian(tol, q):
    """∂p/∂x_k at pose(s) q, (…, 3, D), built from error_jacobian and the
    inputs' coefficient dicts (not from the code under test)."""
    J = MODEL.error_jacobian(q)
    cols = []
    for inp in tol.inputs:
        c = np.zeros(MODEL.n_params)
        for p, v in inp.coefficients.items():
            c[MODEL.param_names.index(p)] += v
        cols.append(J @ c)
    return np.stack(cols, -1)


def _within(est, conf, ref):
    return np.abs(est - ref) <= np.maximum(conf, FLOOR)


# -- linear output: S1 = ST = linear share ---------------------------------------------
@pytest.mark.parametrize("distribution, pose, coordinate", [
    ("normal", 3, "x"), ("uniform", 7, "z")])
def test_linear_output_matches_analytic_share(distribution, pose, coordinate):
    tol = _tiny(distribution, features=(BORE,))
    r = sobol_indices(MODEL, tol, POSES, output="coordinate", pose=pose,
                      coordinate=coordinate, n=1024, seed=11)
    row = _input_jacobian(tol, POSES[pose])["xyz".index(coordinate)]     # (D,)
    var = row**2 * tol.input_sigma**2
    share = var / var.sum()
    assert r.n == 1024 and r.n_evaluations == 1024 * (tol.n_inputs + 2)
    assert np.all(_within(r.S1, r.S1_conf, share)), np.c_[r.S1, r.S1_conf, share]
    assert np.all(_within(r.ST, r.ST_conf, share)), np.c_[r.ST, r.ST_conf, share]


# -- mean square: a quadratic form in normal inputs ---------------------------------------
def _quadratic_form_indices(A, s2):
    """S1, ST of Y = xᵀAx, x ~ N(0, diag(s2)) independent (derivation):
    Var Y = 2 tr((AΣ)²) = 2 Σ_ij A_ij² σ_i² σ_j²;
    E[Y|x_k] = A_kk x_k² + const → Var = 2 A_kk² σ_k⁴;
    Var(Y|x_~k) = 2 A_kk² σ_k⁴ + 4 σ_k² (Σ_{j≠k} A_kj x_j)² (E x³ = 0), whose
    mean is 2 A_kk² σ_k⁴ + 4 σ_k² Σ_{j≠k} A_kj² σ_j²."""
    V = 2.0 * np.sum(A**2 * np.outer(s2, s2))
    d = np.diag(A)
    off = (A**2) @ s2 - d**2 * s2
    return 2 * d**2 * s2**2 / V, (2 * d**2 * s2**2 + 4 * s2 * off) / V


def test_quadratic_form_reference_by_quadrature():
    """The closed form above against brute-force Gauss–Hermite quadrature
    (exact for these polynomials) on a small dense case."""
    rng = np.random.default_rng(0)
    M = rng.normal(size=(3, 3))
    A = M @ M.T
    s = np.array([0.5, 1.0, 2.0])
    z, w = hermegauss(8)
    w = w / w.sum()
    X = np.stack(np.meshgrid(*(s[k] * z for k in range(3)), indexing="ij"), -1)
    Y = np.einsum("...i,ij,...j->...", X, A, X)
    W = w[:, None, None] * w[None, :, None] * w[None, None, :]
    mean = np.sum(W * Y)
    V = np.sum(W * Y**2) - mean**2
    S1, ST = [], []
    for k in range(3):
        wk = np.moveaxis(W, k, 0)
        Yk = np.moveaxis(Y, k, 0)
        cond_mean = np.sum(wk * Yk, axis=(1, 2)) / w                    # E[Y | x_k]
        S1.append((np.sum(w * cond_mean**2) - mean**2) / V)
        # E over x_~k of Var over x_k
        wo = np.sum(wk, axis=0)                                          # weight of x_~k
        m1 = np.sum(wk * Yk, axis=0) / wo
        m2 = np.sum(wk * Yk**2, axis=0) / wo
        ST.append(np.sum(wo * (m2 - m1**2)) / V)
    S1_cf, ST_cf = _quadratic_form_indices(A, s**2)
    np.testing.assert_allclose(S1, S1_cf, rtol=1e-10)
    np.testing.assert_allclose(ST, ST_cf, rtol=1e-10)


def test_mean_square_matches_quadratic_form():
    tol = _tiny("normal")
    r = sobol_indices(MODEL, tol, POSES, output="mean_square", n=1024, seed=5)
    J = _input_jacobian(tol, POSES)                                      # (P, 3, D)
    A = np.einsum("pik,pil->kl", J, J) / POSES.shape[0]
    S1, ST = _quadratic_form_indices(A, tol.input_sigma**2)
    # For this output (chi-square-like, not linear) the bootstrap CIs were
    # about calibrated, not conservative, in trials: N = 1024, 6 seeds, 0–4
    # of 42 outside 1×CI, largest ratio 1.48; at N = 4096 the same picture
    # (0–2 outside, ≤ 1.5), so the reference has no visible bias. With 42
    # comparisons per index, 1×CI would fail by chance alone; the band is
    # Bonferroni at a 5 % family-wise level, z = Φ⁻¹(1 − 0.025/42) = 3.24,
    # i.e. 3.24 / 1.96 = 1.66×CI, plus a count: #outside 1×CI ~ Bin(42, 0.05),
    # P(> 6) = 0.5 %.
    for est, conf, ref in ((r.S1, r.S1_conf, S1), (r.ST, r.ST_conf, ST)):
        z = np.abs(est - ref) / np.maximum(conf, FLOOR)
        assert np.all(z <= 1.66), np.c_[est, conf, ref]
        assert np.sum(z > 1.0) <= 6
    assert S1.sum() < 0.6             # the reference itself is far from additive


# -- |dp|, RMS and max over poses: S1 < ST ---------------------------------------------
@pytest.mark.parametrize("output, kwargs", [
    ("metric", {"metric": "max"}), ("rms", {}), ("norm", {"pose": 2})])
def test_norm_outputs_are_not_additive(output, kwargs):
    tol = _tiny("normal")
    r = sobol_indices(MODEL, tol, POSES[:8], output=output, n=1024, seed=2, **kwargs)
    # The S1 estimates use separate AB columns: their errors are close to
    # independent, so the half-width of their sum is about √Σ conf²; 2× that
    # is a ~4σ margin. The expected effect is large (Σ S1 ≈ 0.5 or less).
    assert r.S1.sum() + 2 * np.sqrt(np.sum(r.S1_conf**2)) < 1.0
    assert r.ST.sum() - 2 * np.sqrt(np.sum(r.ST_conf**2)) > 1.0
    # per input S1 ≤ ST (within the CIs; not "fixed" in the estimator)
    assert np.all(r.S1 <= r.ST + r.S1_conf + r.ST_conf + FLOOR)
    top = np.argsort(-r.ST)[:5]
    assert np.all(r.ST[top] - r.S1[top] > 0)


# -- Ishigami through the generic wrapper ------------------------------------------------
def _ishigami_reference(a=7.0, b=0.1):
    """Closed form (Ishigami & Homma 1990; Sobol' & Levitan 1999)."""
    pi = np.pi
    V1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    V2 = a**2 / 8
    V13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    V = V1 + V2 + V13
    return np.array([V1, V2, 0.0]) / V, np.array([V1 + V13, V2, V13]) / V


def test_ishigami_reproduces_analytic_indices():
    inputs = [ToleranceInput(f"x{i + 1}", "angle", "uniform", -np.pi, np.pi) for i in range(3)]
    r = sobol_for_function(lambda x: Ishigami.evaluate(x, A=7.0, B=0.1), inputs,
                           n=4096, seed=0, description="Ishigami a=7 b=0.1")
    S1, ST = _ishigami_reference()
    np.testing.assert_allclose(S1, [0.3139, 0.4424, 0.0], atol=1e-4)   # sanity of the formula
    np.testing.assert_allclose(ST, [0.5576, 0.4424, 0.2437], atol=1e-4)
    assert np.all(_within(r.S1, r.S1_conf, S1)), np.c_[r.S1, r.S1_conf, S1]
    assert np.all(_within(r.ST, r.ST_conf, ST)), np.c_[r.ST, r.ST_conf, ST]
    assert r.n_evaluations == 4096 * 5


# -- groups ---------------------------------------------------------------------------
def test_group_indices_bound_their_members():
    tol = uniform_tolerances(MODEL, features=(BORE,))
    r = sobol_indices(MODEL, tol, POSES[:8], output="rms", n=1024, seed=8,
                      groupings=("transform", "kind"))
    names = list(tol.names)
    for grouping in ("transform", "kind"):
        g = r.groups[grouping]
        assert sorted(sum(g.members.values(), ())) == sorted(names)
        for i, gname in enumerate(g.names):
            k = [names.index(m) for m in g.members[gname]]
            slack = g.ST_conf[i] + r.S1_conf[k] + FLOOR
            assert np.all(g.ST[i] >= r.S1[k] - slack), (grouping, gname)
            slack = g.ST_conf[i] + r.ST_conf[k] + FLOOR
            assert np.all(g.ST[i] >= r.ST[k] - slack), (grouping, gname)
    # the feature is a one-member group of the transform grouping: its index is
    # the per-input one (same rows; S1 differs by SALib's centring only, ~1e-9)
    g = r.groups["transform"]
    i, k = g.names.index("bore"), names.index("bore")
    np.testing.assert_allclose(g.ST[i], r.ST[k], rtol=1e-12)   # SALib's 1/std rounding
    assert abs(g.S1[i] - r.S1[k]) < 1e-3 * r.S1_conf[k]
    # whole groups swapped: N·(G+2) rows, A and B (and the one-member column) reused
    G = len(g.names)
    assert g.n_evaluations == 1024 * (G + 2) - 3 * 1024
    assert r.n_evaluations == 1024 * (tol.n_inputs + 2) + g.n_evaluations \
        + r.groups["kind"].n_evaluations


# -- RBD-FAST ---------------------------------------------------------------------------
@pytest.mark.parametrize("distribution, pose, coordinate", [
    ("normal", 3, "x"), ("uniform", 7, "z")])
def test_rbd_fast_matches_linear_share(distribution, pose, coordinate):
    tol = _tiny(distribution, features=(BORE,))
    r = rbd_fast_indices(MODEL, tol, POSES, output="coordinate", pose=pose,
                         coordinate=coordinate, samples=4096, seed=1)
    row = _input_jacobian(tol, POSES[pose])["xyz".index(coordinate)]
    var = row**2 * tol.input_sigma**2
    share = var / var.sum()
    assert r.method == "rbd-fast" and np.all(np.isnan(r.ST))
    # RBD-FAST's CI is a plain 95 % half-width from i.i.d. data, not conservative
    # like Sobol's: over 43 comparisons ~2 fall outside 1×CI by chance alone.
    # Bonferroni for 43 comparisons at a 5 % family-wise level: z = 3.25, i.e.
    # 3.25 / 1.96 = 1.66×CI. In trials (16 cases) the largest ratio was 1.04.
    z = np.abs(r.S1 - share) / np.maximum(r.S1_conf, FLOOR)
    assert np.all(z <= 1.66), np.c_[r.S1, r.S1_conf, share]
    assert np.sum(z > 1.0) <= 6          # binomial(43, 0.05): P(> 6) < 1 %


# -- convergence on the robot -----------------------------------------------------------
def test_convergence_on_robot_evaluates_each_row_once(monkeypatch):
    import tolerance.sensitivity as sens
    count = {"robots": 0}

    class Counting(sens.ChainKernel):
        """The exact kernel, counting the robots it is given."""

        def positions(self, q, deltas):
            count["robots"] += np.atleast_2d(deltas).shape[0]
            return super().positions(q, deltas)

        def evaluate(self, q, deltas, *a, **k):
            count["robots"] += np.atleast_2d(deltas).shape[0]
            return super().evaluate(q, deltas, *a, **k)

    monkeypatch.setattr(sens, "ChainKernel", Counting)
    tol = _tiny("normal")
    r = sobol_indices(MODEL, tol, POSES, output="coordinate", pose=3, coordinate="x",
                      n=256, seed=4, converge=Convergence(threshold=0.03, max_n=4096))
    D = tol.n_inputs
    assert r.converged is True and r.history[-1][1] < 0.03
    assert all(w >= 0.03 for _, w in r.history[:-1])
    assert r.n == r.history[-1][0] > 256
    assert count["robots"] - 1 == r.n_evaluations == r.n * (D + 2)     # −1: the nominal
