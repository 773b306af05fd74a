"""Sensitivity layer: validation, input mapping, bookkeeping, quiet SALib calls."""
import json
import warnings

import numpy as np
import pytest
from scipy import stats
from SALib.test_functions import Ishigami

from helpers import puma, uniform_tolerances
from tolerance.kinematics import KinematicModel
from tolerance.sampling import workspace_poses
from tolerance.sensitivity import (GROUPINGS, Convergence, group_labels, rbd_fast_for_function,
                                   rbd_fast_indices, sobol_for_function, sobol_indices)
from tolerance.tolerances import ToleranceInput, ToleranceSet

MODEL = puma()
POSES = workspace_poses(MODEL.limits, 4, "sobol", seed=1)
ISHIGAMI_INPUTS = [ToleranceInput(f"x{i + 1}", "angle", "uniform", -np.pi, np.pi) for i in range(3)]


def ishigami(x):
    return Ishigami.evaluate(x, A=7.0, B=0.1)


def _small_tolerances():
    feature = ToleranceInput("bore", "angle", "normal", -2e-5, 2e-5,
                             coefficients={"link1.dalpha": 1.0, "link2.dalpha": -1.0},
                             feature=True)
    return uniform_tolerances(MODEL, features=(feature,))


# -- constant outputs ------------------------------------------------------------
def test_all_tolerances_zero_raises_clear_message():
    tol = uniform_tolerances(MODEL, length=0.0, angle=0.0)
    assert tol.n_inputs == 0
    with pytest.raises(ValueError, match="output is constant.*no tolerance affects it"):
        sobol_indices(MODEL, tol, POSES, n=64, seed=0)
    with pytest.raises(ValueError, match="output is constant.*no tolerance affects it"):
        rbd_fast_indices(MODEL, tol, POSES, samples=256, seed=0)


def test_output_no_input_moves_raises_instead_of_nan():
    # One link along x at q = 0: tool.db moves the tool point along y only,
    # so the x coordinate of the error does not depend on it.
    m = KinematicModel.from_dh([0.0], [1.0], [0.0])
    ts = ToleranceSet((ToleranceInput("tool.db", "length", "uniform", -1e-3, 1e-3,
                                      coefficients={"tool.db": 1.0}),), tuple(m.param_names))
    with pytest.raises(ValueError, match="output is constant.*no tolerance affects it"):
        sobol_indices(m, ts, np.zeros((1, 1)), output="coordinate", pose=0, coordinate="x",
                      n=64, seed=0)
    with pytest.raises(ValueError, match="output is constant.*no tolerance affects it"):
        sobol_for_function(lambda x: np.full(x.shape[0], 2.5), ISHIGAMI_INPUTS, n=64, seed=0)
    with pytest.raises(ValueError, match="output is constant.*no tolerance affects it"):
        rbd_fast_for_function(lambda x: np.zeros(x.shape[0]), ISHIGAMI_INPUTS, samples=256,
                              seed=0)


# -- validation --------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    (dict(n=1000), "n must be a power of two"),
    (dict(n=1), "n must be a power of two"),
    (dict(seed=-1), "seed must be a non-negative int"),
    (dict(output="mean"), "output must be one of"),
    (dict(metric="p99"), "metric must be one of"),
    (dict(output="coordinate", coordinate="x"), "needs pose"),
    (dict(output="coordinate", pose=9, coordinate="x"), "needs pose"),
    (dict(output="coordinate", pose=0, coordinate="w"), "needs coordinate in"),
    (dict(output="norm", pose=0, coordinate="x"), "coordinate is only used"),
    (dict(output="metric", pose=0), "pose is only used"),
    (dict(groupings=("link",)), "grouping must be one of"),
    (dict(groupings=(("mine", ["a", "b"]),)), "need one label per input"),
    (dict(converge=Convergence(max_n=32)), "max_n must be ≥ n"),
    (dict(chunk=0), "chunk must be a positive number"),
])
def test_bad_options_raise(kwargs, match):
    args = dict(n=64, seed=0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        sobol_indices(MODEL, _small_tolerances(), POSES, **args)


def test_convergence_options_are_validated():
    with pytest.raises(ValueError, match="converge.max_n must be a power of two"):
        Convergence(max_n=1000)
    with pytest.raises(ValueError, match="threshold must be positive"):
        Convergence(threshold=0.0)


# -- input mapping -------------------------------------------------------------------
def test_inputs_map_through_their_own_distributions():
    """Uniform, normal and one-sided ranges reach the function with the right
    marginals (the Saltelli rows mix A and B columns; each column is still
    uniform on [0, 1] before the inverse CDF)."""
    inputs = [ToleranceInput("u", "length", "uniform", -1e-3, 1e-3),
              ToleranceInput("n", "length", "normal", -3e-3, 3e-3, k=3.0),
              ToleranceInput("u1", "length", "uniform", -0.1, 0.2),
              ToleranceInput("n1", "angle", "normal", -0.1, 0.2, k=3.0)]
    seen = []

    def f(x):
        seen.append(x.copy())
        return x @ np.array([1.0, 2.0, 3.0, 4.0])

    sobol_for_function(f, inputs, n=1024, seed=5)
    x = np.concatenate(seen)
    assert x.shape == (1024 * (4 + 2), 4)
    dists = [stats.uniform(-1e-3, 2e-3), stats.norm(0.0, 1e-3),
             stats.uniform(-0.1, 0.3), stats.norm(0.05, 0.05)]   # σ = width / (2k)
    for j, dist in enumerate(dists):
        col = x[:, j]
        # scrambled Sobol' points: moments far closer than the iid 5-SE band used here
        se = dist.std() / np.sqrt(col.size)
        assert abs(col.mean() - dist.mean()) < 5 * se, j
        assert col.std() == pytest.approx(dist.std(), rel=0.02), j
        assert stats.kstest(col, dist.cdf).statistic < 0.01, j
    assert x[:, 0].min() >= -1e-3 and x[:, 0].max() <= 1e-3
    assert x[:, 2].min() >= -0.1 and x[:, 2].max() <= 0.2


def test_group_labels_and_feature_names_that_clash():
    feats = (ToleranceInput("base", "angle", "normal", -1e-5, 1e-5,
                            coefficients={"base.dalpha": 1.0, "tool.dalpha": 1.0}, feature=True),
             ToleranceInput("tilt", "length", "uniform", -1e-5, 1e-5,
                            coefficients={"link1.da": 1.0}, feature=True))
    tol = uniform_tolerances(MODEL, features=feats)
    tr = group_labels(tol, "transform")
    assert tr[:6] == ["base"] * 6 and tr[-2:] == ["base (feature)", "tilt"]
    assert len(set(tr)) == 7 + 2
    kind = group_labels(tol, "kind")
    assert kind[:3] == ["angle"] * 3 and kind[3:6] == ["length"] * 3
    assert kind[-2:] == ["angle", "length"]     # a feature: the kind of its own tolerance
    assert group_labels(tol, "feature") == ["parameters"] * 42 + ["base (feature)", "tilt"]


# -- bookkeeping -------------------------------------------------------------------------
def test_result_frame_records_and_json():
    tol = _small_tolerances()
    r = sobol_indices(MODEL, tol, POSES, output="rms", n=64, seed=2, groupings=GROUPINGS)
    D = tol.n_inputs
    df = r.to_frame()
    assert list(df.columns) == ["S1", "S1_conf", "ST", "ST_conf", "linear_share"]
    assert list(df.index) == tol.names
    rec = r.to_records()
    assert len(rec) == D
    assert set(rec[0]) == {"name", "S1", "S1_conf", "ST", "ST_conf", "linear_share", "method"}
    assert all(type(v) is float for row in rec for k, v in row.items()
               if k not in ("name", "method"))
    assert rec[0]["method"] == "sobol" and "linear_share" in r.methods
    assert "not a Sobol index" in r.methods["linear_share"]
    json.dumps(r.to_dict())
    assert set(r.groups) == set(GROUPINGS)
    assert r.groups["feature"].names == ("parameters", "bore")
    assert r.groups["transform"].names[-1] == "bore"
    assert r.n == 64 and r.converged is None
    assert r.timing.sampling > 0 and r.timing.evaluation > 0 and r.timing.analysis > 0
    np.testing.assert_array_equal(r.S1_clipped, np.maximum(r.S1, 0.0))
    assert r.linear_share.sum() == pytest.approx(1.0)

    rb = rbd_fast_indices(MODEL, tol, POSES, output="rms", samples=256, seed=2)
    rows = rb.to_records()
    assert rows[0]["method"] == "rbd-fast" and rows[0]["ST"] is None
    assert rb.n == 256 and rb.n_evaluations == 256
    json.dumps(rb.to_dict())


def test_chunk_size_does_not_change_results():
    tol = _small_tolerances()
    a = sobol_indices(MODEL, tol, POSES, output="metric", metric="p95", n=64, seed=4)
    b = sobol_indices(MODEL, tol, POSES, output="metric", metric="p95", n=64, seed=4, chunk=37)
    for k in ("S1", "S1_conf", "ST", "ST_conf"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_seed_zero_is_reproducible_and_seeds_differ():
    # SALib's sobol.analyze treats seed=0 as "no seed": the bootstrap must not
    # fall back to NumPy's global generator.
    a = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=256, seed=0)
    b = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=256, seed=0)
    np.testing.assert_array_equal(a.S1_conf, b.S1_conf)
    np.testing.assert_array_equal(a.ST, b.ST)
    c = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=256, seed=1)
    assert not np.array_equal(a.ST, c.ST)


def test_salib_warnings_and_prints_stay_inside(capsys):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=64, seed=0,
                           groupings=(("pairs", ["a", "a", "b"]),))
        rbd_fast_for_function(ishigami, ISHIGAMI_INPUTS, samples=256, seed=0)
    assert [str(w.message) for w in caught] == []
    assert capsys.readouterr().out == ""


def test_one_member_group_equals_member():
    """Same seed → same scramble → the group run's A, B and the one-member AB
    column are the per-input run's rows, and the bootstrap draws are the same."""
    r = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=512, seed=3,
                           groupings=(("split", ["g13", "x2", "g13"]),))
    g = r.groups["split"]
    assert g.names == ("g13", "x2")
    assert g.members == {"g13": ("x1", "x3"), "x2": ("x2",)}
    # ST (shift-invariant) agrees to rounding. S1 less so: SALib centres Y by the mean
    # of all rows of its run before Saltelli's S1 estimator, and the two runs'
    # other columns differ; the shift moves S1 by Δmean·mean(AB − A)/Var,
    # here ~1e-9 — far inside the CI (~0.07), so compare at 1e-3 of it.
    np.testing.assert_allclose(g.ST[1], r.ST[1], rtol=1e-12)   # SALib's 1/std rounding
    np.testing.assert_allclose(g.ST_conf[1], r.ST_conf[1], rtol=1e-12)
    assert abs(g.S1[1] - r.S1[1]) < 1e-3 * r.S1_conf[1]
    assert abs(g.S1_conf[1] - r.S1_conf[1]) < 1e-3 * r.S1_conf[1]
    # N·(G+2) rows, of which A, B and the x2 column come from the per-input run
    assert g.n_evaluations == 512 * (2 + 2) - 3 * 512


def test_single_group_is_exact_one():
    r = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=64, seed=0,
                           groupings=(("all", ["all"] * 3),))
    g = r.groups["all"]
    assert g.method == "exact" and g.n_evaluations == 0
    assert (g.S1[0], g.ST[0], g.S1_conf[0], g.ST_conf[0]) == (1.0, 1.0, 0.0, 0.0)


# -- convergence ---------------------------------------------------------------------
def test_convergence_doubles_and_evaluates_only_new_rows():
    calls = []

    def f(x):
        calls.append(x.shape[0])
        return ishigami(x)

    r = sobol_for_function(f, ISHIGAMI_INPUTS, n=128, seed=0, chunk=10**6,
                           converge=Convergence(threshold=0.05, max_n=1 << 14))
    assert r.converged is True
    ns = [h[0] for h in r.history]
    assert ns == [128 * 2**i for i in range(len(ns))] and ns[-1] == r.n and len(ns) > 1
    assert r.history[-1][1] < 0.05 and all(w >= 0.05 for _, w in r.history[:-1])
    top = np.argsort(-r.ST)[:5]
    assert max(r.S1_conf[top].max(), r.ST_conf[top].max()) < 0.05
    # every row once: N_final·(D+2) in all, each doubling only its new half
    assert sum(calls) == r.n * 5 == r.n_evaluations
    assert calls == [128 * 5] + [n // 2 * 5 for n in ns[1:]]
    # the result at the N reached is the plain run at that N
    plain = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=r.n, seed=0)
    np.testing.assert_array_equal(plain.ST, r.ST)


def test_convergence_stops_at_max_n():
    r = sobol_for_function(ishigami, ISHIGAMI_INPUTS, n=64, seed=0,
                           converge=Convergence(threshold=1e-4, max_n=256))
    assert r.converged is False and r.n == 256 and r.n_evaluations == 256 * 5
    assert [h[0] for h in r.history] == [64, 128, 256]


@pytest.mark.parametrize("D, n, groups", [(5, 64, None), (42, 1024, None), (7, 32, "abcabcd"),
                                          (6, 16, "xxxxxx"), (4, 8, "wxyz"), (9, 128, "aabbbcccd")])
def test_vectorised_saltelli_rows_are_salibs(D, n, groups):
    """The array-built Saltelli design equals SALib's point-by-point one, row
    for row (no groups, groups, one group — which SALib drops — and groups
    that are the names)."""
    from SALib.sample import sobol as sobol_sample
    from tolerance.sensitivity import saltelli_rows
    names = [f"x{i}" for i in range(D)]
    problem = {"num_vars": D, "names": names, "bounds": [[0.0, 1.0]] * D}
    if groups is not None:
        problem["groups"] = names if groups == "wxyz" else list(groups)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = sobol_sample.sample(dict(problem), n, calc_second_order=False, scramble=True,
                                  seed=np.random.default_rng(11))
        got = saltelli_rows(dict(problem), n, seed=np.random.default_rng(11))
    assert got.shape == ref.shape
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("D, n, groups, kind", [(5, 64, None, "ishigami"), (42, 1024, None, "sum"),
                                                (7, 32, "abcabcd", "sum"), (3, 16, None, "const"),
                                                (6, 128, None, "one_dead")])
def test_vectorised_sobol_analysis_is_salibs(D, n, groups, kind):
    """The array-wise analysis equals SALib's sobol.analyze (second order
    off) — indices and bootstrap half-widths — on the same outputs and seed:
    plain, grouped, a constant model, and an input with no effect."""
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample
    from tolerance.sensitivity import sobol_analysis
    names = [f"x{i}" for i in range(D)]
    problem = {"num_vars": D, "names": names, "bounds": [[-np.pi, np.pi]] * D}
    if groups is not None:
        problem["groups"] = list(groups)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        X = sobol_sample.sample(dict(problem), n, calc_second_order=False, scramble=True,
                                seed=np.random.default_rng(3))
        w = np.linspace(1.0, 2.0, D)
        y = {"ishigami": lambda: np.sin(X[:, 0]) + 7 * np.sin(X[:, 1]) ** 2
             + 0.1 * X[:, 2] ** 4 * np.sin(X[:, 0]),
             "sum": lambda: X @ w + 0.3 * X[:, 0] * X[:, 1],
             "const": lambda: np.full(X.shape[0], 2.5),
             "one_dead": lambda: X[:, :-1] @ w[:-1]}[kind]()
        ref = sobol_analyze.analyze(dict(problem), y, calc_second_order=False, num_resamples=100,
                                    conf_level=0.95, print_to_console=False, seed=12345)
    got = sobol_analysis(dict(problem), y, seed=12345)
    for k, g in zip(("S1", "S1_conf", "ST", "ST_conf"), got):
        np.testing.assert_allclose(g, np.asarray(ref[k], dtype=float), rtol=1e-12, atol=1e-15,
                                   err_msg=k)
