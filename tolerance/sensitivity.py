"""Variance-based sensitivity of one scalar accuracy output to the tolerance inputs.

Sobol indices through SALib (DOMAIN.md §4): Saltelli's design
(`SALib.sample.sobol.sample`, scrambled Sobol' points, no second order) on
the unit cube, mapped column by column through each input's inverse CDF
(`ToleranceSet.inputs_from_unit`: the real distributions — SALib's own
`norm` reads its bounds as [mean, sd] and is never used), the model evaluated
exactly in chunks of robots, and `SALib.analyze.sobol.analyze` for the
first-order index S1 and the total index ST with bootstrap 95 % half-widths.

Inputs are the tolerance inputs of a `ToleranceSet`: toleranced parameters
and drawing features (a feature is one independent input moving several
parameters). Outputs (one scalar per robot, the workspace poses fixed for
all rows), see `OUTPUTS`:

- ``metric``: the robot-level accuracy metric (`max`, `rms` or `p95` over
  the poses of |dp|, `propagate.robot_metric`) [m];
- ``rms``: the RMS of |dp| over the poses [m] (the same as metric="rms");
- ``mean_square``: the mean over the poses of |dp|² [m²];
- ``coordinate``: one coordinate (x, y or z, mounting frame) of dp at one
  pose [m] — a linear output for small tolerances, where S1 = ST = linear share;
- ``norm``: |dp| at one pose [m].

For |dp|, the RMS and the max, S1 < ST (a sum of S1 below 1) is expected and
correct: these outputs are not additive in the inputs. The estimators are
SALib's, left as they are: a small negative S1 is estimator noise around 0
and is kept raw in the arrays (`SensitivityResult.S1_clipped` is the
explicitly clipped view).

Groupings (`GROUPINGS`) are separate SALib runs with ``groups`` in the
problem (whole groups swapped, N·(G+2) rows); only group indices come out of
them:

- ``transform``: a parameter input goes to its transform (the part of its
  name before the dot); each feature is a group of its own;
- ``kind``: ``length`` or ``angle`` — a feature goes to the kind of its own
  tolerance (a bore's angular tolerance is an ``angle`` input even when its
  coefficients move translations too);
- ``feature``: each feature is a group of its own and all parameter inputs
  form one group ``parameters`` (grouping the parameters by transform here
  would repeat the ``transform`` grouping). Answers: how much does each
  drawing feature matter against all individual parameter tolerances together.

A feature whose name is also a transform's (or ``parameters``) is labelled
``"<name> (feature)"`` in both groupings. A grouping with a single
group holds every input: its indices are 1 by definition, reported exactly
with method ``"exact"`` (SALib would silently ignore a one-group ``groups``
entry and sample as if there were none).

Randomness (STYLE.md §5): the scrambling of the Saltelli design comes from
`block_rng(seed, Stream.SENSITIVITY, 0)` — the same for the per-input run
and every grouping at the same N, so the A and B matrices (and the AB column
of a one-member group) coincide and are evaluated once; the bootstrap of
`sobol.analyze` is seeded from block 1 (never with 0: SALib treats a seed of
0 as "no seed" and would draw from NumPy's global generator), RBD-FAST's
bootstrap from block 2. RBD-FAST's plain Monte-Carlo sample is the
population of `propagate` with the same seed (`Stream.ROBOTS`): a given-data
method reusing that sample.

Convergence: with the same scramble the N-point Saltelli design is the first
N·(D+2) rows of the 2N-point one (SALib 1.6 builds the rows point by point
from `qmc.Sobol(2D).random(N)`, whose first N points do not depend on how
many are drawn); doubling N therefore evaluates only the new rows (checked,
not assumed: the old rows are compared bit for bit).
"""
from __future__ import annotations

import contextlib
import io
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Optional, Sequence, Union

import numpy as np
import pandas as pd

from .jit import HAVE_NUMBA, njit
from .linear import linear_propagation
from .kernels import ChainKernel, JointEffects
from .propagate import METRICS
from .sampling import Stream, block_rng, draw_inputs
from .tolerances import ToleranceInput, ToleranceSet

__all__ = ["OUTPUTS", "GROUPINGS", "Convergence", "GroupIndices", "SensitivityResult",
           "Timing", "group_labels", "sobol_indices", "sobol_for_function",
           "rbd_fast_indices", "rbd_fast_for_function"]

OUTPUTS = ("metric", "rms", "mean_square", "coordinate", "norm")
GROUPINGS = ("transform", "kind", "feature")
COORDINATES = ("x", "y", "z")
NUM_RESAMPLES = 100          # bootstrap resamples for the confidence intervals
CONF_LEVEL = 0.95            # the *_conf fields are half-widths at this level
RBD_HARMONICS = 10           # RBD-FAST's interference parameter M (SALib default)
_CHUNK_ROBOT_POSES = 1 << 18  # robot-poses per call of model.positions
# Block ids of Stream.SENSITIVITY: one per use.
_SCRAMBLE_BLOCK, _SOBOL_BOOTSTRAP_BLOCK, _RBD_BOOTSTRAP_BLOCK = 0, 1, 2

METHODS = {
    "sobol": "Sobol indices: Saltelli design (SALib sobol.sample, scrambled, no second "
             "order), Saltelli 2010 S1 and Jansen ST estimators (SALib sobol.analyze), "
             "bootstrap 95 % half-widths",
    "rbd-fast": "RBD-FAST first-order index from a plain Monte-Carlo sample (SALib "
                "rbd_fast.analyze, M = 10, bias-corrected), bootstrap 95 % half-width; "
                "no total index",
    "exact": "one group holds every input: S1 = ST = 1 by definition",
    "linear": "first-order share of the mean-square error, pooled over the workspace "
              "poses (analytic, from the error Jacobian): not a Sobol index",
}


class Timing(NamedTuple):
    """Wall-clock seconds: SALib sampling; mapping + model evaluation; SALib analysis."""
    sampling: float
    evaluation: float
    analysis: float


@dataclass(frozen=True)
class Convergence:
    """Double N until the widest CI (S1_conf and ST_conf) of the `top`
    contributors by ST is below `threshold`, or N reaches `max_n`."""
    threshold: float = 0.02
    max_n: int = 1 << 14
    top: int = 5

    def __post_init__(self):
        if not self.threshold > 0:
            raise ValueError(f"converge.threshold must be positive, got {self.threshold}")
        _check_power_of_two(self.max_n, "converge.max_n")
        if int(self.top) < 1:
            raise ValueError(f"converge.top must be at least 1, got {self.top}")


def _nan_none(v):
    v = float(v)
    return None if not math.isfinite(v) else v


@dataclass(frozen=True)
class GroupIndices:
    """Indices of the groups of one grouping (its own SALib run).

    A one-member group's ST equals its member's ST of the per-input run to
    rounding (same rows, same bootstrap draws); its S1 agrees to ~1e-9 only,
    because SALib centres Y by the mean of all rows of a run before the S1
    estimator (which is not shift-invariant).

    names : group names in first-appearance order;  members : name → input names
    S1, S1_conf, ST, ST_conf : (G,) arrays (raw; *_conf are 95 % half-widths)
    """
    grouping: str
    names: tuple
    members: dict
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    method: str
    n: int
    n_evaluations: int

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame({"S1": self.S1, "S1_conf": self.S1_conf, "ST": self.ST,
                             "ST_conf": self.ST_conf},
                            index=pd.Index(self.names, name="group"))

    def to_records(self) -> list:
        return [{"name": g, "members": list(self.members[g]),
                 "S1": _nan_none(self.S1[i]), "S1_conf": _nan_none(self.S1_conf[i]),
                 "ST": _nan_none(self.ST[i]), "ST_conf": _nan_none(self.ST_conf[i]),
                 "method": self.method} for i, g in enumerate(self.names)]


@dataclass(frozen=True)
class SensitivityResult:
    """Sensitivity indices of one scalar output to the tolerance inputs.

    names : input names, in the ToleranceSet's order
    S1, S1_conf, ST, ST_conf : (D,) raw estimates and 95 % bootstrap
        half-widths (ST, ST_conf are NaN for RBD-FAST, which has no total index).
        S1 may be slightly negative: estimator noise around 0, kept raw.
    linear_share : (D,) first-order share of the mean-square error pooled over
        the workspace poses (`methods["linear_share"]`); NaN when not available.
    method : "sobol" or "rbd-fast" — the method of S1 … ST_conf;
        `methods` says which method produced which column (see METHODS).
    output : what the output is, in words with its unit
    n : Sobol: the base sample size N reached (rows N·(D+2)); RBD-FAST: samples
    n_evaluations : robots (rows) evaluated in this call, groupings included
    groups : grouping name → GroupIndices
    converged : None without a convergence mode, else whether the threshold was met
    history : ((N, widest CI of the top contributors), …) of the convergence mode
    """
    names: tuple
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    linear_share: np.ndarray
    method: str
    output: str
    n: int
    n_evaluations: int
    seed: int
    timing: Timing
    groups: dict = field(default_factory=dict)
    converged: Optional[bool] = None
    history: tuple = ()
    methods: dict = field(default_factory=dict)

    @property
    def S1_clipped(self) -> np.ndarray:
        """S1 with the (noise) negative estimates set to 0 — a view for display;
        the raw values stay in `S1`."""
        return np.maximum(self.S1, 0.0)

    def to_frame(self) -> pd.DataFrame:
        """One row per input: S1, S1_conf, ST, ST_conf, linear_share (dimensionless)."""
        return pd.DataFrame({"S1": self.S1, "S1_conf": self.S1_conf, "ST": self.ST,
                             "ST_conf": self.ST_conf, "linear_share": self.linear_share},
                            index=pd.Index(self.names, name="input"))

    def to_records(self) -> list:
        """JSON-ready rows (plain floats, NaN → None), in input order."""
        return [{"name": nm, "S1": _nan_none(self.S1[k]), "S1_conf": _nan_none(self.S1_conf[k]),
                 "ST": _nan_none(self.ST[k]), "ST_conf": _nan_none(self.ST_conf[k]),
                 "linear_share": _nan_none(self.linear_share[k]), "method": self.method}
                for k, nm in enumerate(self.names)]

    def to_dict(self) -> dict:
        """Records plus what produced them (JSON-ready)."""
        return {
            "output": self.output, "method": self.method, "methods": dict(self.methods),
            "n": self.n, "n_evaluations": self.n_evaluations, "seed": self.seed,
            "conf_level": CONF_LEVEL, "converged": self.converged,
            "history": [{"n": int(n), "widest_ci": _nan_none(w)} for n, w in self.history],
            "timing_s": {k: round(v, 4) for k, v in self.timing._asdict().items()},
            "inputs": self.to_records(),
            "groups": {g: r.to_records() for g, r in self.groups.items()},
        }


# -- validation helpers --------------------------------------------------------
def _check_power_of_two(n, what):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2 or n & (n - 1):
        raise ValueError(f"{what} must be a power of two ≥ 2, got {n!r}")
    return int(n)


def _check_seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return int(seed)


def _as_tolerance_set(inputs) -> ToleranceSet:
    if isinstance(inputs, ToleranceSet):
        return inputs
    inputs = tuple(inputs)
    for inp in inputs:
        if not isinstance(inp, ToleranceInput):
            raise ValueError(f"inputs must be ToleranceInput objects or a ToleranceSet, "
                             f"got {type(inp).__name__}")
    return ToleranceSet(inputs, tuple(sorted({p for i in inputs for p in i.coefficients})))


def _check_converge(converge, n):
    if converge is None:
        return None
    if isinstance(converge, (int, float)) and not isinstance(converge, bool):
        converge = Convergence(threshold=float(converge))
    if not isinstance(converge, Convergence):
        raise ValueError(f"converge must be None, a threshold or a Convergence, got {converge!r}")
    if converge.max_n < n:
        raise ValueError(f"converge.max_n must be ≥ n = {n}, got {converge.max_n}")
    return converge


# -- groupings -----------------------------------------------------------------
def group_labels(tolerances, grouping: str) -> list:
    """Group label of every input for a built-in grouping (see the module doc).

    >>> from tolerance.tolerances import ToleranceInput, ToleranceSet
    >>> ts = ToleranceSet((ToleranceInput("base.da", "length", "uniform", -1, 1,
    ...                                   coefficients={"base.da": 1.0}),
    ...                    ToleranceInput("bore", "angle", "normal", -1, 1,
    ...                                   coefficients={"base.dalpha": 1.0}, feature=True)),
    ...                   ("base.dalpha", "base.da"))
    >>> group_labels(ts, "transform"), group_labels(ts, "kind"), group_labels(ts, "feature")
    (['base', 'bore'], ['length', 'angle'], ['parameters', 'bore'])
    """
    ts = _as_tolerance_set(tolerances)
    if grouping == "kind":
        return [inp.kind for inp in ts.inputs]
    if grouping not in GROUPINGS:
        raise ValueError(f"grouping must be one of {GROUPINGS} or a (name, labels) pair, "
                         f"got {grouping!r}")
    transforms = [inp.name.split(".")[0] for inp in ts.inputs]
    # the same feature label in both groupings, never merged with a parameter group
    taken = {t for t, inp in zip(transforms, ts.inputs) if not inp.feature} | {"parameters"}
    return [(f"{inp.name} (feature)" if inp.name in taken else inp.name) if inp.feature
            else (t if grouping == "transform" else "parameters")
            for t, inp in zip(transforms, ts.inputs)]


def _groupings(groupings, ts) -> list:
    """[(name, labels)], validated."""
    if isinstance(groupings, str):
        groupings = (groupings,)
    out = []
    for g in groupings:
        if isinstance(g, str):
            out.append((g, group_labels(ts, g)))
        else:
            try:
                name, labels = g
            except (TypeError, ValueError):
                raise ValueError(f"a grouping must be one of {GROUPINGS} or a (name, labels) "
                                 f"pair, got {g!r}") from None
            labels = [str(x) for x in labels]
            if len(labels) != ts.n_inputs:
                raise ValueError(f"grouping {name!r}: need one label per input "
                                 f"({ts.n_inputs}), got {len(labels)}")
            out.append((str(name), labels))
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        raise ValueError(f"grouping names must be unique, got {names}")
    return out


# -- SALib calls, quiet ----------------------------------------------------------
@contextlib.contextmanager
def _quiet():
    """SALib's warnings and prints stay inside the numeric layer."""
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        yield


def _problem(names, labels=None) -> dict:
    p = {"num_vars": len(names), "names": list(names), "bounds": [[0.0, 1.0]] * len(names)}
    if labels is not None:
        p["groups"] = list(labels)
    return p


def saltelli_rows(problem, n, *, seed) -> np.ndarray:
    """The rows of ``SALib.sample.sobol.sample(problem, n, calc_second_order=False,
    scramble=True, seed=seed)`` on the unit cube, built in arrays: per base
    point A, then A with the columns of each group (each input without
    groups) taken from B, then B — SALib's order, from the same scrambled
    Sobol' points of dimension 2D (SALib builds them point by point in
    Python: 1.4 s at D = 42, N = 1024). Bounds must be [0, 1] (so that
    SALib's scaling is the identity).
    """
    from scipy.stats import qmc
    from SALib.util import _check_groups, compute_groups_matrix
    D = int(problem["num_vars"])
    if any(tuple(b) != (0.0, 1.0) for b in problem["bounds"]):
        raise ValueError("saltelli_rows samples the unit cube: bounds must be [0, 1]")
    groups = _check_groups(problem)
    if groups:
        _, names = compute_groups_matrix(groups)
        member = np.array([[g == nm for g in groups] for nm in names], dtype=bool)
    else:
        member = np.eye(D, dtype=bool)
    base = qmc.Sobol(d=2 * D, scramble=True, seed=seed).random(int(n))
    A, B = base[:, :D], base[:, D:]
    Dg = member.shape[0]
    out = np.empty((base.shape[0], Dg + 2, D))
    out[:, 0] = A
    out[:, 1:Dg + 1] = np.where(member[None], B[:, None, :], A[:, None, :])
    out[:, Dg + 1] = B
    return out.reshape(-1, D)


def _saltelli(problem, n, seed) -> np.ndarray:
    with _quiet():
        return saltelli_rows(problem, n, seed=block_rng(seed, Stream.SENSITIVITY, _SCRAMBLE_BLOCK))


def _analysis_seed(seed, block) -> int:
    # ≥ 1: SALib's sobol.analyze tests `if seed:` and would use the global RNG for 0
    return int(block_rng(seed, Stream.SENSITIVITY, block).integers(1, 2**31 - 1))


def _analyze_sobol(problem, y, seed):
    return sobol_analysis(problem, y, seed=_analysis_seed(seed, _SOBOL_BOOTSTRAP_BLOCK))


_BOOTSTRAP_COLUMNS = 8      # inputs resampled at once: (N, resamples, 8) floats at a time

if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _bootstrap_nb(A, B, AB, r, var, ok, s1r, st_r):
        """SALib's first- and total-order estimators on the bootstrap rows r
        (N, R) of every input at once: s1r, st_r (R, D); resample k's
        variance var[k] (ok[k]: above eps, else 0 as SALib)."""
        N, R = r.shape
        D = AB.shape[1]
        acc1 = np.empty(D)
        acc2 = np.empty(D)
        for k in range(R):
            for j in range(D):
                acc1[j] = 0.0
                acc2[j] = 0.0
            for i in range(N):
                ii = r[i, k]
                a, b = A[ii], B[ii]
                for j in range(D):
                    d = AB[ii, j] - a
                    acc1[j] += b * d
                    acc2[j] += d * d
            for j in range(D):
                if ok[k]:
                    s1r[k, j] = (acc1[j] / N) / var[k]
                    st_r[k, j] = 0.5 * (acc2[j] / N) / var[k]
                else:
                    s1r[k, j] = 0.0
                    st_r[k, j] = 0.0


def sobol_analysis(problem, y, *, seed: int, num_resamples: int = NUM_RESAMPLES,
                   conf_level: float = CONF_LEVEL):
    """(S1, S1_conf, ST, ST_conf) of `SALib.analyze.sobol.analyze` without
    second order — the same centring, estimators (Saltelli 2010 S1, Jansen ST),
    bootstrap rows (its generator, seeded the same) and degenerate cases — in
    arrays over the inputs: SALib resamples input by input (0.2–0.3 s for
    D = 42, N = 1024, more than the model runs); rows tested equal to SALib's.
    seed ≥ 1 (SALib uses the global RNG for 0)."""
    from SALib.util import extract_group_names
    from scipy.stats import norm
    _, D = extract_group_names(problem)
    y = np.asarray(y, dtype=float).ravel()
    step = D + 2
    if y.size % step:
        raise RuntimeError("the model outputs are not N·(D + 2) Saltelli rows")
    N = y.size // step
    with np.errstate(invalid="ignore", divide="ignore"):     # a constant model: NaN, as SALib
        Y = (y - y.mean()) / y.std()
    A, B = Y[0::step], Y[step - 1::step]
    AB = np.stack([Y[j + 1::step] for j in range(D)], axis=1)                  # (N, D)
    r = np.random.default_rng(seed).integers(N, size=(N, num_resamples))
    Z = norm.ppf(0.5 + conf_level / 2)
    eps = np.finfo(float).eps

    def indices(a, b, ab):
        # a, b (N, …); ab (N, …, k): SALib's first_order and total_order
        both = np.r_[a, b]
        if np.ptp(both) <= eps:
            z = np.zeros(ab.shape[1:])
            return z, z
        var = np.var(both, axis=0)[..., None]
        ok = var > eps
        s1 = np.divide(np.mean(b[..., None] * (ab - a[..., None]), axis=0), var,
                       out=np.zeros(ab.shape[1:]), where=ok)
        st = np.divide(0.5 * np.mean((a[..., None] - ab) ** 2, axis=0), var,
                       out=np.zeros(ab.shape[1:]), where=ok)
        return s1, st

    S1, ST = indices(A, B, AB)
    Ar, Br = A[r], B[r]                                                         # (N, R)
    spread = np.ptp(np.r_[Ar, Br]) != 0.0
    S1c, STc = np.zeros(D), np.zeros(D)
    both = np.r_[Ar, Br]
    if HAVE_NUMBA and np.ptp(both) > eps and np.all(np.isfinite(AB)):
        # one pass over the resampled rows for all inputs (sums in row order,
        # not numpy's pairwise ones: the same figures to ~1e-15)
        var = np.var(both, axis=0)
        s1r, str_ = np.empty((r.shape[1], D)), np.empty((r.shape[1], D))
        _bootstrap_nb(np.ascontiguousarray(A), np.ascontiguousarray(B),
                      np.ascontiguousarray(AB), np.ascontiguousarray(r), var, var > eps,
                      s1r, str_)
        if spread:
            S1c, STc = Z * s1r.std(axis=0, ddof=1), Z * str_.std(axis=0, ddof=1)
        return S1, S1c, ST, STc
    for j0 in range(0, D, _BOOTSTRAP_COLUMNS):
        cols = slice(j0, min(D, j0 + _BOOTSTRAP_COLUMNS))
        s1r, str_ = indices(Ar, Br, AB[:, cols][r])                               # (R, k)
        if spread:
            S1c[cols] = Z * s1r.std(axis=0, ddof=1)
            STc[cols] = Z * str_.std(axis=0, ddof=1)
    return S1, S1c, ST, STc


def _analyze_rbd(problem, x, y, seed):
    from SALib.analyze import rbd_fast
    with _quiet():
        S = rbd_fast.analyze(problem, x, y, M=RBD_HARMONICS, num_resamples=NUM_RESAMPLES,
                             conf_level=CONF_LEVEL, print_to_console=False,
                             seed=block_rng(seed, Stream.SENSITIVITY, _RBD_BOOTSTRAP_BLOCK))
    return np.asarray(S["S1"], dtype=float), np.asarray(S["S1_conf"], dtype=float)


# -- evaluation ------------------------------------------------------------------
class _Evaluator:
    """Maps input rows to outputs in chunks; counts rows and time."""

    def __init__(self, func, ts, chunk, progress, floor, description):
        self.func, self.ts, self.chunk = func, ts, int(chunk)
        self.progress, self.floor, self.description = progress, floor, description
        self.count = 0
        self.planned = 0
        self.seconds = 0.0

    def unit(self, U) -> np.ndarray:
        """Outputs for unit-cube rows U (m, D), mapped by the inverse CDFs."""
        return self._run(U, self.ts.inputs_from_unit)

    def inputs(self, X) -> np.ndarray:
        return self._run(X, None)

    def _run(self, rows, mapping):
        t0 = time.perf_counter()
        m = rows.shape[0]
        self.planned += m
        y = np.empty(m)
        for start in range(0, m, self.chunk):
            stop = min(m, start + self.chunk)
            x = rows[start:stop] if mapping is None else mapping(rows[start:stop])
            out = np.asarray(self.func(x), dtype=float).reshape(-1)
            if out.shape != (stop - start,):
                raise ValueError(f"the function must return one value per row: "
                                 f"{stop - start} rows gave shape {out.shape}")
            y[start:stop] = out
            self.count += stop - start
            if self.progress is not None:
                self.progress(self.count, self.planned)
        if not np.all(np.isfinite(y)):
            raise ValueError(f"{self.description}: the output is not finite for "
                             f"{int(np.sum(~np.isfinite(y)))} of {m} rows")
        self.seconds += time.perf_counter() - t0
        return y

    def check_not_constant(self, y):
        spread = float(np.ptp(y)) if y.size else 0.0
        floor = self.floor if self.floor is not None else \
            64 * np.finfo(float).eps * float(np.max(np.abs(y), initial=0.0))
        if spread <= floor:
            raise ConstantOutputError(f"{self.description}: the output is constant over the "
                             f"{y.size} sampled rows (spread {spread:.3g}, numerical floor "
                             f"{floor:.3g}), so no tolerance affects it and its "
                             f"sensitivity indices are undefined")


class ConstantOutputError(ValueError):
    """The output does not vary: no tolerance affects it, indices are undefined."""


def _no_inputs(description):
    return ConstantOutputError(f"{description}: the output is constant: there are no tolerance "
                      f"inputs (D = 0; zero tolerances are not inputs), so no tolerance "
                      f"affects it")


def _model_output(model, ts, poses, output, metric, pose, coordinate, effects=None):
    """(func x → y, description, constancy floor, poses used)."""
    if output not in OUTPUTS:
        raise ValueError(f"output must be one of {OUTPUTS}, got {output!r}")
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    if poses.ndim != 2 or poses.shape[1] != model.n_joints or poses.shape[0] < 1:
        raise ValueError(f"poses must have shape (P ≥ 1, {model.n_joints}), got {poses.shape}")
    P = poses.shape[0]
    if output in ("coordinate", "norm"):
        if pose is None or isinstance(pose, bool) or not isinstance(pose, (int, np.integer)) \
                or not -P <= pose < P:
            raise ValueError(f"output {output!r} needs pose = an index into the {P} poses, "
                             f"got {pose!r}")
        pose = int(pose) % P
        q = poses[pose:pose + 1]
    else:
        if pose is not None:
            raise ValueError(f"pose is only used with output 'coordinate' or 'norm', "
                             f"got pose={pose!r} with output {output!r}")
        q = poses
    if output == "coordinate":
        if coordinate not in COORDINATES:
            raise ValueError(f"output 'coordinate' needs coordinate in {COORDINATES}, "
                             f"got {coordinate!r}")
        c = COORDINATES.index(coordinate)
    elif coordinate is not None:
        raise ValueError(f"coordinate is only used with output 'coordinate', got "
                         f"coordinate={coordinate!r} with output {output!r}")
    p_nom = model.positions(q, np.zeros((1, model.n_params)))       # (1, P', 3)
    # Below this spread the output is rounding noise of positions of size |p|.
    floor = 1e3 * np.finfo(float).eps * max(1.0, float(np.max(np.abs(p_nom))))
    if output == "metric":
        desc = f"{metric} over {P} poses of the position error |dp| [m]"
    elif output == "rms":
        desc = f"RMS over {P} poses of the position error |dp| [m]"
    elif output == "mean_square":
        desc = f"mean over {P} poses of the squared position error |dp|² [m²]"
        floor = floor * floor
    elif output == "coordinate":
        desc = f"{coordinate} coordinate of the position error dp at pose {pose} [m]"
    else:
        desc = f"position error |dp| at pose {pose} [m]"

    kernel = ChainKernel(model)
    p_nom_k = kernel.positions(q, np.zeros((1, model.n_params)))
    eff = None
    if effects is not None:
        # Deterministic effects only (deflection, tilt): quantisation would act
        # as noise outside the inputs, and it is far below the tolerances.
        sel = slice(pose, pose + 1) if output in ("coordinate", "norm") else slice(None)
        eff = JointEffects(effects.q_actual[sel],
                           None if effects.tilt is None else effects.tilt[sel])
        desc += " (with drive deflection" + (", bearing tilt)" if eff.tilt is not None else ")")

    def func(x):
        d = ts.to_deltas(x)
        if output == "coordinate":
            if eff is None:
                return (kernel.positions(q, d) - p_nom_k)[:, 0, c]
            p = kernel.positions(eff.q_actual, d)[:, 0]
            if eff.tilt is not None:
                p = p @ eff.tilt[0].T
            return p[:, c] - p_nom_k[0, 0, c]
        # The exact fused kernel: per-robot metric without storing (S, P, 3).
        code = "max" if output == "norm" else ("rms" if output in ("rms", "mean_square") else metric)
        y = kernel.evaluate(q, d, code, effects=eff).metric
        return y * y if output == "mean_square" else y

    return func, desc, floor, q


def _chunk(chunk, n_poses):
    if chunk is None:
        return max(1, _CHUNK_ROBOT_POSES // max(1, n_poses))
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be a positive number of robots, got {chunk!r}")
    return int(chunk)


# -- the Sobol core ------------------------------------------------------------------
def _widest_ci(S1_conf, ST, ST_conf, top):
    order = np.argsort(-ST, kind="stable")[:top]
    return float(np.nanmax(np.concatenate([S1_conf[order], ST_conf[order]])))


def _group_run(ev, ts, name, labels, n, seed, U_main, y_main, clock):
    names = list(pd.unique(np.array(labels, dtype=object)))
    members = {g: tuple(inp.name for inp, lab in zip(ts.inputs, labels) if lab == g)
               for g in names}
    G, D = len(names), ts.n_inputs
    if G == 1:
        one = np.ones(1)
        return GroupIndices(name, tuple(names), members, one, np.zeros(1), one.copy(),
                            np.zeros(1), "exact", n, 0)
    problem = _problem(ts.names, labels)
    t0 = time.perf_counter()
    U = _saltelli(problem, n, seed)
    clock["sampling"] += time.perf_counter() - t0
    # Rows shared with the per-input run (same scramble, same N): A, B and the
    # AB column of each one-member group. Reused only where bit-identical.
    src = np.full((n, G + 2), -1, dtype=np.int64)
    base_main = np.arange(n)[:, None] * (D + 2)
    src[:, [0]] = base_main
    src[:, [G + 1]] = base_main + D + 1
    index = {nm: k for k, nm in enumerate(ts.names)}
    for g, gname in enumerate(names):
        if len(members[gname]) == 1:
            src[:, [g + 1]] = base_main + 1 + index[members[gname][0]]
    src = src.reshape(-1)
    have = src >= 0
    have[have] = np.all(U[have] == U_main[src[have]], axis=1)
    y = np.empty(U.shape[0])
    y[have] = y_main[src[have]]
    before = ev.count
    y[~have] = ev.unit(U[~have])
    t0 = time.perf_counter()
    S1, S1c, ST, STc = _analyze_sobol(problem, y, seed)
    clock["analysis"] += time.perf_counter() - t0
    return GroupIndices(name, tuple(names), members, S1, S1c, ST, STc, "sobol", n,
                        ev.count - before)


def _sobol(ev, ts, *, n, seed, groupings, converge, linear_share, description):
    clock = {"sampling": 0.0, "analysis": 0.0}
    problem = _problem(ts.names)
    U_prev = None
    y = np.empty(0)
    history = []
    converged = None
    n_cur = n
    while True:
        t0 = time.perf_counter()
        U = _saltelli(problem, n_cur, seed)
        clock["sampling"] += time.perf_counter() - t0
        m_old = y.size
        if m_old and not np.array_equal(U[:m_old], U_prev):   # prefix property broken
            m_old, y = 0, np.empty(0)
        y = np.concatenate([y, ev.unit(U[m_old:])])
        if m_old == 0:
            ev.check_not_constant(y)
        t0 = time.perf_counter()
        S1, S1c, ST, STc = _analyze_sobol(problem, y, seed)
        clock["analysis"] += time.perf_counter() - t0
        if converge is None:
            break
        widest = _widest_ci(S1c, ST, STc, converge.top)
        history.append((n_cur, widest))
        if widest < converge.threshold:
            converged = True
            break
        if n_cur >= converge.max_n:
            converged = False
            break
        n_cur *= 2
        U_prev = U
    groups = {name: _group_run(ev, ts, name, labels, n_cur, seed, U, y, clock)
              for name, labels in _groupings(groupings, ts)}
    return SensitivityResult(
        names=tuple(ts.names), S1=S1, S1_conf=S1c, ST=ST, ST_conf=STc,
        linear_share=linear_share, method="sobol", output=description, n=n_cur,
        n_evaluations=ev.count, seed=seed,
        timing=Timing(clock["sampling"], ev.seconds, clock["analysis"]),
        groups=groups, converged=converged, history=tuple(history),
        methods={"S1": METHODS["sobol"], "ST": METHODS["sobol"],
                 "linear_share": METHODS["linear"],
                 **{f"groups.{g}": METHODS[r.method] for g, r in groups.items()}})


# -- public API ----------------------------------------------------------------------
def sobol_indices(model, tolerances, poses, *, output: str = "metric", metric: str = "max",
                  pose: Optional[int] = None, coordinate: Optional[str] = None,
                  n: int = 1024, seed: int = 0, groupings: Sequence = (),
                  converge: Union[None, float, Convergence] = None,
                  chunk: Optional[int] = None,
                  progress: Optional[Callable[[int, int], None]] = None,
                  effects=None) -> SensitivityResult:
    """Sobol S1 and ST of one scalar accuracy output to the tolerance inputs.

    model : KinematicModel;  tolerances : ToleranceSet (D inputs)
    poses : ndarray (P, n_joints) [rad, m], fixed for all rows
    output : one of OUTPUTS (module doc); metric : 'max' | 'rms' | 'p95' for
        output='metric'; pose : pose index for 'coordinate' and 'norm';
        coordinate : 'x' | 'y' | 'z' for 'coordinate' (mounting frame)
    n : base sample size N, a power of two (N·(D+2) robots are evaluated)
    seed : int, keyword-only (scramble and bootstrap, Stream.SENSITIVITY)
    groupings : names from GROUPINGS and/or (name, labels) pairs, labels one
        group name per input; each is its own SALib run at the final N
    converge : None, a threshold, or a Convergence: double N until the widest
        CI of the top-5 contributors by ST is below the threshold or max_n
    chunk : robots per call of model.positions (default ≤ 2^18 robot-poses)
    progress : called as progress(robots done, robots planned so far)

    Returns a SensitivityResult with method 'sobol'; its `linear_share` is the
    first-order share of the mean-square error pooled over all `poses`.
    Raises ValueError if the output is constant (no input, or no input moves it).

    >>> import numpy as np
    >>> from tolerance.kinematics import KinematicModel
    >>> from tolerance.tolerances import ToleranceInput, ToleranceSet
    >>> m = KinematicModel.from_dh([0.0], [1.0], [0.0])          # one link, 1 m
    >>> ts = ToleranceSet((ToleranceInput("tool.da", "length", "uniform", -1e-3, 1e-3,
    ...                                   coefficients={"tool.da": 1.0}),
    ...                    ToleranceInput("tool.db", "length", "uniform", -2e-3, 2e-3,
    ...                                   coefficients={"tool.db": 1.0})), tuple(m.param_names))
    >>> r = sobol_indices(m, ts, np.zeros((1, 1)), output="coordinate", pose=0,
    ...                   coordinate="x", n=256, seed=1)
    >>> np.round(r.ST, 1), r.n_evaluations
    (array([1., 0.]), 1024)
    """
    n = _check_power_of_two(n, "n")
    seed = _check_seed(seed)
    converge = _check_converge(converge, n)
    func, desc, floor, q = _model_output(model, tolerances, poses, output, metric, pose,
                                         coordinate, effects)
    if tolerances.n_inputs == 0:
        raise _no_inputs(desc)
    _groupings(groupings, tolerances)                       # validate before any work
    share = linear_propagation(model, tolerances, np.atleast_2d(poses)).linear_share
    ev = _Evaluator(func, tolerances, _chunk(chunk, q.shape[0]), progress, floor, desc)
    return _sobol(ev, tolerances, n=n, seed=seed, groupings=groupings, converge=converge,
                  linear_share=np.asarray(share, dtype=float), description=desc)


def sobol_for_function(func: Callable[[np.ndarray], np.ndarray], inputs, *, n: int,
                       seed: int, groupings: Sequence = (),
                       converge: Union[None, float, Convergence] = None,
                       chunk: int = 1 << 16, description: str = "f(x)",
                       progress: Optional[Callable[[int, int], None]] = None
                       ) -> SensitivityResult:
    """Sobol indices of a plain function of the inputs, with the same mapping,
    sampling and analysis as `sobol_indices`.

    func : x (rows, D) in the inputs' own units → y (rows,)
    inputs : ToleranceSet or sequence of ToleranceInput (their distributions;
        coefficients may be empty). `linear_share` is NaN.

    >>> import numpy as np
    >>> from tolerance.tolerances import ToleranceInput
    >>> xs = [ToleranceInput(f"x{i}", "length", "uniform", -1.0, 1.0) for i in range(2)]
    >>> r = sobol_for_function(lambda x: x[:, 0] + 2 * x[:, 1], xs, n=256, seed=0)
    >>> np.round(r.S1, 1), np.round(r.ST, 1)
    (array([0.2, 0.8]), array([0.2, 0.8]))
    """
    n = _check_power_of_two(n, "n")
    seed = _check_seed(seed)
    converge = _check_converge(converge, n)
    ts = _as_tolerance_set(inputs)
    if ts.n_inputs == 0:
        raise _no_inputs(description)
    _groupings(groupings, ts)
    ev = _Evaluator(func, ts, _chunk(chunk, 1), progress, None, description)
    return _sobol(ev, ts, n=n, seed=seed, groupings=groupings, converge=converge,
                  linear_share=np.full(ts.n_inputs, np.nan), description=description)


def _rbd(ev, ts, samples, seed, linear_share, description):
    t0 = time.perf_counter()
    x = draw_inputs(ts, seed=seed, start=0, stop=samples, stream=Stream.ROBOTS)
    t_sample = time.perf_counter() - t0
    y = ev.inputs(x)
    ev.check_not_constant(y)
    t0 = time.perf_counter()
    S1, S1c = _analyze_rbd(_problem(ts.names), x, y, seed)
    t_an = time.perf_counter() - t0
    nan = np.full(ts.n_inputs, np.nan)
    return SensitivityResult(
        names=tuple(ts.names), S1=S1, S1_conf=S1c, ST=nan, ST_conf=nan.copy(),
        linear_share=linear_share, method="rbd-fast", output=description, n=samples,
        n_evaluations=ev.count, seed=seed, timing=Timing(t_sample, ev.seconds, t_an),
        methods={"S1": METHODS["rbd-fast"], "linear_share": METHODS["linear"]})


def _check_samples(samples):
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) \
            or samples < 4 * RBD_HARMONICS:
        raise ValueError(f"samples must be an int ≥ {4 * RBD_HARMONICS} for RBD-FAST, "
                         f"got {samples!r}")
    return int(samples)


def rbd_fast_indices(model, tolerances, poses, *, output: str = "metric", metric: str = "max",
                     pose: Optional[int] = None, coordinate: Optional[str] = None,
                     samples: int = 4096, seed: int = 0, chunk: Optional[int] = None,
                     progress: Optional[Callable[[int, int], None]] = None,
                     effects=None) -> SensitivityResult:
    """Cheap given-data first-order indices (RBD-FAST) of the same outputs.

    The plain Monte-Carlo sample is the population `propagate(..., seed=seed)`
    draws (Stream.ROBOTS), `samples` robots. Only S1 and S1_conf come out
    (ST, ST_conf are NaN); method 'rbd-fast'. Options as in `sobol_indices`.
    """
    samples = _check_samples(samples)
    seed = _check_seed(seed)
    func, desc, floor, q = _model_output(model, tolerances, poses, output, metric, pose,
                                         coordinate, effects)
    if tolerances.n_inputs == 0:
        raise _no_inputs(desc)
    share = linear_propagation(model, tolerances, np.atleast_2d(poses)).linear_share
    ev = _Evaluator(func, tolerances, _chunk(chunk, q.shape[0]), progress, floor, desc)
    return _rbd(ev, tolerances, samples, seed, np.asarray(share, dtype=float), desc)


def rbd_fast_for_function(func: Callable[[np.ndarray], np.ndarray], inputs, *,
                          samples: int = 4096, seed: int, chunk: int = 1 << 16,
                          description: str = "f(x)") -> SensitivityResult:
    """RBD-FAST first-order indices of a plain function of the inputs."""
    samples = _check_samples(samples)
    seed = _check_seed(seed)
    ts = _as_tolerance_set(inputs)
    if ts.n_inputs == 0:
        raise _no_inputs(description)
    ev = _Evaluator(func, ts, _chunk(chunk, 1), None, None, description)
    return _rbd(ev, ts, samples, seed, np.full(ts.n_inputs, np.nan), description)
