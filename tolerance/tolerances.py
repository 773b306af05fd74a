"""Tolerances as random inputs: each toleranced parameter or drawing feature
is one independent input x_j; the error vector of a robot is δ = Σ_j x_j C_j.

Values are SI (m, rad). A parameter input moves one parameter with
coefficient 1; a feature input moves several with its own coefficients
(dimensionless between quantities of one kind, m/rad or rad/m across kinds).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtri

DISTRIBUTIONS = ("normal", "uniform")
# Φ⁻¹ of 0 or 1 is infinite: keep unit samples this far inside (0, 1).
_U_CLIP = 1e-12


@dataclass(frozen=True)
class ToleranceInput:
    """One random input: a toleranced parameter or a drawing feature.

    name : "link1.dalpha" for a parameter, the feature's name for a feature.
    kind : "length" or "angle" — the kind of the tolerance itself.
    distribution : "normal" (σ = (high − low) / (2k), mean at the middle)
        or "uniform" on [low, high].
    low, high : tolerance limits [m or rad]; ±t gives (−t, +t).
    coefficients : parameter name → coefficient; δ_param += x · coefficient.
    text : the tolerance as the design wrote it, for reports.
    """

    name: str
    kind: str
    distribution: str
    low: float
    high: float
    k: float = 3.0
    coefficients: dict = field(default_factory=dict)
    feature: bool = False
    text: str = ""

    def __post_init__(self):
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"{self.name}: distribution must be one of {DISTRIBUTIONS}, "
                             f"got {self.distribution!r}")
        if not self.high > self.low:
            raise ValueError(f"{self.name}: tolerance limits must satisfy low < high, "
                             f"got [{self.low}, {self.high}]")
        if not self.k > 0:
            raise ValueError(f"{self.name}: k must be positive, got {self.k}")

    @property
    def mean(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def sigma(self) -> float:
        width = self.high - self.low
        if self.distribution == "normal":
            return width / (2.0 * self.k)
        return width / np.sqrt(12.0)

    @property
    def half_width(self) -> float:
        """Half the tolerance band, t of ±t [m or rad]."""
        return 0.5 * (self.high - self.low)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Map unit samples u ∈ [0, 1] to this input (inverse CDF)."""
        u = np.asarray(u, dtype=float)
        if self.distribution == "uniform":
            return self.low + u * (self.high - self.low)
        return self.mean + self.sigma * ndtri(np.clip(u, _U_CLIP, 1.0 - _U_CLIP))


@dataclass(frozen=True)
class ToleranceSet:
    """All random inputs of a design, over the model's parameter vector."""

    inputs: tuple
    param_names: tuple

    def __post_init__(self):
        index = {p: i for i, p in enumerate(self.param_names)}
        for inp in self.inputs:
            for p in inp.coefficients:
                if p not in index:
                    raise ValueError(f"{inp.name}: unknown parameter {p!r}")
        object.__setattr__(self, "_index", index)
        # Inputs that set one parameter with coefficient 1, each parameter once:
        # those are copied in one step; the rest are added element by element.
        cols, params, seen = [], [], set()
        for j, inp in enumerate(self.inputs):
            (p, c), = inp.coefficients.items() if len(inp.coefficients) == 1 else ((None, None),)
            if p is not None and c == 1.0 and p not in seen:
                cols.append(j)
                params.append(index[p])
                seen.add(p)
        object.__setattr__(self, "_unit_columns", (np.array(cols, int), np.array(params, int)))
        object.__setattr__(self, "_unit_set", frozenset(cols))

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    def names(self) -> list:
        return [inp.name for inp in self.inputs]

    @property
    def coefficient_matrix(self) -> np.ndarray:
        """C, shape (n_inputs, n_params): δ = x @ C."""
        C = np.zeros((self.n_inputs, self.n_params))
        for j, inp in enumerate(self.inputs):
            for p, c in inp.coefficients.items():
                C[j, self._index[p]] += c
        return C

    @property
    def input_mean(self) -> np.ndarray:
        return np.array([inp.mean for inp in self.inputs], dtype=float)

    @property
    def input_sigma(self) -> np.ndarray:
        return np.array([inp.sigma for inp in self.inputs], dtype=float)

    @property
    def delta_mean(self) -> np.ndarray:
        """E[δ], shape (n_params,) [m, rad]."""
        return self.input_mean @ self.coefficient_matrix if self.n_inputs else np.zeros(self.n_params)

    @property
    def delta_cov(self) -> np.ndarray:
        """Cov[δ] = Cᵀ diag(σ²) C, shape (n_params, n_params)."""
        C = self.coefficient_matrix
        return (C.T * self.input_sigma**2) @ C if self.n_inputs else np.zeros((self.n_params,) * 2)

    @property
    def has_uniform(self) -> bool:
        return any(inp.distribution == "uniform" for inp in self.inputs)

    def inputs_from_deviates(self, z: np.ndarray, u=None) -> np.ndarray:
        """Inputs from standard normals z (n, n_inputs) and, if some input is
        uniform, uniforms u on (0, 1) of the same shape: a normal input takes
        its column of z, a uniform one its column of u, so a column's values
        do not depend on the distributions of the other columns. z is
        overwritten."""
        x = z
        x *= self.input_sigma
        x += self.input_mean
        uni = [j for j, inp in enumerate(self.inputs) if inp.distribution == "uniform"]
        if uni:
            if u is None:
                raise ValueError("uniform inputs need uniform deviates u")
            for j in uni:
                inp = self.inputs[j]
                x[:, j] = inp.low + (inp.high - inp.low) * u[:, j]
        return x

    def scaled(self, scale) -> "ToleranceSet":
        """The same inputs with their bands scaled: [low, high] → f·[low, high]
        (so with the same deviates every input value scales by its f); the
        texts say the new bands in the design's units."""
        from dataclasses import replace
        scale = np.broadcast_to(np.asarray(scale, dtype=float), (self.n_inputs,))
        return ToleranceSet(tuple(replace(inp, low=inp.low * f, high=inp.high * f,
                                          text=band_text(inp, f))
                                  for inp, f in zip(self.inputs, scale)), self.param_names)

    def inputs_from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map unit-cube samples (n, n_inputs) through each input's inverse CDF
        (`ToleranceInput.ppf`, its arithmetic element by element, on all the
        uniform and all the normal columns at once)."""
        u = np.asarray(u, dtype=float)
        if not self.n_inputs:
            return np.zeros((u.shape[0], 0))
        if not hasattr(self, "_ppf_arrays"):
            uni = np.array([inp.distribution == "uniform" for inp in self.inputs])
            arr = lambda f: np.array([f(inp) for inp in self.inputs], dtype=float)
            object.__setattr__(self, "_ppf_arrays", (
                uni, arr(lambda i: i.low), arr(lambda i: i.high - i.low), arr(lambda i: i.mean),
                arr(lambda i: i.sigma)))
        uni, low, width, mean, sigma = self._ppf_arrays
        out = np.empty(u.shape)
        if uni.any():
            out[:, uni] = low[uni] + u[:, uni] * width[uni]
        if not uni.all():
            nor = ~uni
            out[:, nor] = mean[nor] + sigma[nor] * ndtri(np.clip(u[:, nor], _U_CLIP, 1.0 - _U_CLIP))
        return out

    @property
    def delta_terms(self) -> tuple:
        """`to_deltas` as arrays, for a compiled copy of it: (identity,
        unit inputs, their parameters, then the added terms' inputs,
        parameters and coefficients in the order they are added)."""
        cols, params = self._unit_columns
        identity = (len(cols) == self.n_inputs == self.n_params and np.array_equal(cols, params)
                    and np.array_equal(cols, np.arange(self.n_params)))
        terms = [(j, self._index[p], c) for j, inp in enumerate(self.inputs)
                 if j not in self._unit_set for p, c in inp.coefficients.items()]
        tj, tp, tc = (np.array(v, dtype=t) for v, t in
                      zip(zip(*terms) if terms else ((), (), ()), (np.int64, np.int64, float)))
        return identity, cols.astype(np.int64), params.astype(np.int64), tj, tp, tc

    def to_deltas(self, x: np.ndarray) -> np.ndarray:
        """Error vectors δ = x @ C, shape (n, n_params) [m, rad].

        Formed element by element (not a GEMM), so that each robot's δ is
        bit-identical whatever the number of rows in the batch.
        """
        x = np.asarray(x, dtype=float)
        cols, params = self._unit_columns
        if (len(cols) == self.n_inputs == self.n_params and np.array_equal(cols, params)
                and np.array_equal(cols, np.arange(self.n_params))):
            return x.copy()          # every parameter toleranced, in order: δ is x
        d = np.zeros(x.shape[:-1] + (self.n_params,))
        d[..., params] = x[..., cols]
        for j, inp in enumerate(self.inputs):
            if j in self._unit_set:
                continue
            for p, c in inp.coefficients.items():
                d[..., self._index[p]] += x[..., j] * c
        return d


def band_text(inp: ToleranceInput, f: float) -> str:
    """Input inp's band ×f as text, in the unit its text uses (mm / arcsec
    when it names none).

    >>> band_text(ToleranceInput("a", "length", "normal", -1e-4, 1e-4, text="±0.1 mm"), 2.0)
    '±0.2 mm'
    """
    from .units import parse_quantity
    if f == 1.0:
        return inp.text
    dimension = "length" if inp.kind == "length" else "angle"
    unit, per_unit = ("mm", 1e-3) if dimension == "length" else ("arcsec", np.pi / 648000)
    words = inp.text.replace("/", " ").split()
    if words:
        try:                                  # the design's own unit, as the loader reads it
            per_unit, unit = parse_quantity(f"1 {words[-1]}", dimension), words[-1]
        except ValueError:
            pass
    lo, hi = inp.low * f / per_unit, inp.high * f / per_unit
    if np.isclose(lo, -hi):
        return f"±{hi:.3g} {unit}"
    return f"+{hi:.3g}/{lo:+.3g} {unit}"
