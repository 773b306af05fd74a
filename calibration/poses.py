"""Choice of measurement configurations: m of N candidates that maximise an
observability index of the scaled identification stack (DOMAIN.md §5).

The stack of every candidate is built once at the nominal (δ = 0) with the
scaling of :mod:`calibration.identify` — the compliance scale from the RMS
torque over ALL candidates, so that every subset is judged in the same units —
and projected on the identifiable subspace of the whole candidate set (L
directions; the null space is common to all subsets). A set S then has the
information matrix ``M_S = Σ_{i∈S} B_iᵀ B_i`` (B_i the candidate's projected
block), whose eigenvalues are the squares of the set's L identifiable
singular values.

Search: greedy construction (add the candidate that maximises the index;
while the set is still rank-deficient, the proxy ``log det(M_S + εI)``,
ε = 1e-9·trace(M_all)/(N·L)), then exchange sweeps: for each member in turn,
the best swap with a non-member, taken if it improves the index; stop after a
sweep without a swap or after ``max_sweeps``. The search ranks candidates by
the eigenvalues of the L×L information matrices (cheap updates of M_S); the
values it REPORTS come from ``svd`` of the selected stack
(:func:`calibration.observability.observability_indices`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tolerance.jit import HAVE_NUMBA, njit

from .identify import check_configurations, scaled_stack
from .observability import INDEX_NAMES, DEFAULT_RANK_RTOL, observability_indices

__all__ = ["PoseSelection", "select_poses", "random_poses", "pose_set_indices"]

_IMPROVE_RTOL = 1e-12     # a swap must improve the index by more than this (relative)


@dataclass(frozen=True)
class PoseSelection:
    """Result of :func:`select_poses`.

    indices : (m,) indices into the candidates, ascending.
    index : name of the maximised index ("O1" … "O5").
    value : its value for the selected set, from svd [1/m].
    observability : all indices of the selected set (svd).
    greedy_value : the index after the greedy construction (svd).
    rank : L, identifiable directions of the candidate set.
    m : set size; sweeps, swaps : exchange work done.
    success, message : the exchange reached a set no single swap improves?
    """

    indices: np.ndarray
    index: str
    value: float
    observability: dict
    greedy_value: float
    rank: int
    m: int
    sweeps: int
    swaps: int
    success: bool
    message: str


def _check_index(index):
    if index not in INDEX_NAMES:
        raise ValueError(f"index must be one of {INDEX_NAMES}, got {index!r}")
    return index


class _Candidates:
    """Projected blocks of all candidates (built once)."""

    def __init__(self, model, candidates, *, measure, noise_position, noise_orientation,
                 scale_length, compliance_torques, compliance_joints, extra_columns,
                 rank_rtol):
        q = check_configurations(model, candidates, "candidates", "N")
        st = scaled_stack(model, q, measure=measure, noise_position=noise_position,
                          noise_orientation=noise_orientation, scale_length=scale_length,
                          compliance_torques=compliance_torques,
                          compliance_joints=compliance_joints)
        N, rows = q.shape[0], st.row_weight.size
        G = st.A.reshape(N, rows, -1)
        if extra_columns is not None:
            X = np.asarray(extra_columns, dtype=float)
            if X.ndim != 3 or X.shape[:2] != (N, rows):
                raise ValueError(f"extra_columns must have shape ({N}, {rows}, k) "
                                 f"(candidates, rows, extra parameters), got {X.shape}")
            scale = np.sqrt(np.mean(X[:, :3] ** 2, axis=(0, 1)))
            scale = np.where(scale > 0, scale, 1.0)
            G = np.concatenate([G, X * st.row_weight[None, :, None] / scale], -1)
        A = G.reshape(N * rows, -1)
        _, s, Vt = np.linalg.svd(A, full_matrices=False)
        L = int(np.sum(s > rank_rtol * s[0])) if s[0] > 0 else 0
        if L == 0:
            raise ValueError("the candidates' stack has rank 0: nothing is observable")
        self.q, self.N, self.rows, self.L = q, N, rows, L
        self.G = G                                            # (N, rows, n) scaled blocks
        self.B = G @ Vt[:L].T                                 # (N, rows, L)
        self.info = np.swapaxes(self.B, -1, -2) @ self.B      # (N, L, L)
        self.ridge = 1e-9 * float(np.trace(self.info.sum(0))) / (N * L)

    def indices_of(self, idx):
        idx = np.asarray(idx, dtype=int)
        return observability_indices(self.G[idx].reshape(idx.size * self.rows, -1),
                                     rank=self.L, m=idx.size)


def _score(M, index, m):
    """Index of information matrices M (..., L, L) via their eigenvalues."""
    lam = np.clip(np.linalg.eigvalsh(M), 0.0, None)           # ascending
    s = np.sqrt(lam)
    s1, sL = s[..., -1], s[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        if index == "O1":
            out = np.exp(np.mean(np.log(s), axis=-1)) / np.sqrt(m)
        elif index == "O2":
            out = sL / s1
        elif index == "O3":
            out = sL
        elif index == "O4":
            out = sL * sL / s1
        else:
            out = 1.0 / np.sum(1.0 / s, axis=-1)
    return np.nan_to_num(out, nan=0.0, posinf=0.0)


def _scores_added(M, B, info, index, m, ridge):
    """Index of M + B_kᵀB_k for every candidate block B_k (N, rows, L).

    O1 (a power of det M) through the determinant lemma,
    det(M + BᵀB) = det M · det(I + B M⁻¹ Bᵀ): rows × rows determinants
    instead of an L × L eigen-decomposition per candidate; the other indices
    need the spectrum.
    """
    if index != "O1":
        return _score(M + info, index, m)
    L = M.shape[-1]
    sign, logdet = np.linalg.slogdet(M)
    if sign <= 0:
        return np.full(B.shape[0], -np.inf) if ridge is None else \
            _proxy(M + info, ridge)
    N, rows = B.shape[:2]
    try:
        Lc = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return np.full(N, -np.inf) if ridge is None else _proxy(M + info, ridge)
    # B·M⁻¹·Bᵀ = W·Wᵀ with W = B·L⁻ᵀ: one GEMM for all candidates (a stacked
    # matmul of N tiny blocks costs ten times as much); I + W·Wᵀ is positive
    # definite, its log-determinant from a Cholesky factor per candidate.
    W = (B.reshape(N * rows, L) @ np.linalg.inv(Lc).T).reshape(N, rows, L)
    ld = _logdet_gram(W)
    total = logdet + ld
    return np.exp(total / (2.0 * L)) / np.sqrt(m)


if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _chol_logdet_nb(K, r):
        """log det of the symmetric r × r matrix whose lower triangle K holds,
        by an in-place Cholesky factor; −inf when it is not positive definite."""
        total = 0.0
        for j in range(r):
            d = K[j, j]
            for l in range(j):
                d -= K[j, l] * K[j, l]
            if not d > 0.0:
                return -np.inf
            d = np.sqrt(d)
            K[j, j] = d
            total += 2.0 * np.log(d)
            for i in range(j + 1, r):
                v = K[i, j]
                for l in range(j):
                    v -= K[i, l] * K[j, l]
                K[i, j] = v / d
        return total


def _logdet_gram_np(W):
    K = np.einsum("nil,njl->nij", W, W) + np.eye(W.shape[1])
    sk, ld = np.linalg.slogdet(K)
    return np.where(sk > 0, ld, -np.inf)


if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _logdet_gram_nb(W, out):
        """log det(I + W_k·W_kᵀ) of every block W_k (rows × L), by Cholesky."""
        N, r, L = W.shape
        K = np.empty((r, r))
        for k in range(N):
            for i in range(r):
                for j in range(i + 1):
                    acc = 1.0 if i == j else 0.0
                    for l in range(L):
                        acc += W[k, i, l] * W[k, j, l]
                    K[i, j] = acc
            out[k] = _chol_logdet_nb(K, r)


def _logdet_gram(W):
    """log det(I + W_k·W_kᵀ) for blocks W (N, rows, L)."""
    if not HAVE_NUMBA:
        return _logdet_gram_np(W)
    out = np.empty(W.shape[0])
    _logdet_gram_nb(np.ascontiguousarray(W), out)
    return out


class _O1Exchange:
    """O1's exchange phase without an L×L product per member: with C = B·M⁻¹
    and G_k = B_k·M⁻¹·B_kᵀ for the current set, the set without member b has
    (Woodbury) B_k·(M − bᵀb)⁻¹·B_kᵀ = G_k + X_k·S⁻¹·X_kᵀ, X_k = C_k·bᵀ,
    S = I − b·M⁻¹·bᵀ, and det(M − bᵀb) = det M · det S. Rebuilt when the set
    changes; a member whose removal leaves M singular goes the direct way."""

    def __init__(self, M, B):
        self.M = M
        sign, self.logdet = np.linalg.slogdet(M)
        self.ok = sign > 0
        if self.ok:
            N, rows, L = B.shape
            self.C = (B.reshape(N * rows, L) @ np.linalg.inv(M)).reshape(N, rows, L)
            self.G = np.einsum("nil,njl->nij", self.C, B)

    def scores_without(self, j, B, info, m):
        N, rows, L = B.shape
        if self.ok:
            b, c = B[j], self.C[j]
            S = np.eye(rows) - c @ b.T
            sign, ld_S = np.linalg.slogdet(S)
            if sign > 0 and np.linalg.cond(S) < 1e6:
                ld = _logdet_without(self.C, self.G, np.ascontiguousarray(b),
                                     np.linalg.inv(S))
                return np.exp((self.logdet + ld_S + ld) / (2.0 * L)) / np.sqrt(m)
        return _scores_added(self.M - info[j], B, info, "O1", m, None)


def _logdet_without_np(C, G, b, Sinv):
    X = C @ b.T                                               # (N, r, r)
    K = G + X @ Sinv @ np.swapaxes(X, -1, -2) + np.eye(b.shape[0])
    sk, ld = np.linalg.slogdet(K)
    return np.where(sk > 0, ld, -np.inf)


if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _logdet_without_nb(k0, k1, C, G, b, Sinv, out):
        """log det(I + G_k + X_k·S⁻¹·X_kᵀ), X_k = C_k·bᵀ, per candidate k of
        k0 … k1−1 (Cholesky)."""
        N, r, L = C.shape
        X = np.empty((r, r))
        Y = np.empty((r, r))
        K = np.empty((r, r))
        for k in range(k0, k1):
            # position (3 rows) and pose (6): a row's sums side by side in
            # registers, each still in the order of l (the same bits) — one
            # sum at a time waits on every add
            if r == 3:
                for i in range(3):
                    a0 = a1 = a2 = 0.0
                    for l in range(L):
                        c = C[k, i, l]
                        a0 += c * b[0, l]
                        a1 += c * b[1, l]
                        a2 += c * b[2, l]
                    X[i, 0], X[i, 1], X[i, 2] = a0, a1, a2
            elif r == 6:
                for i in range(6):
                    a0 = a1 = a2 = a3 = a4 = a5 = 0.0
                    for l in range(L):
                        c = C[k, i, l]
                        a0 += c * b[0, l]
                        a1 += c * b[1, l]
                        a2 += c * b[2, l]
                        a3 += c * b[3, l]
                        a4 += c * b[4, l]
                        a5 += c * b[5, l]
                    X[i, 0], X[i, 1], X[i, 2] = a0, a1, a2
                    X[i, 3], X[i, 4], X[i, 5] = a3, a4, a5
            else:
                for i in range(r):
                    for j in range(r):
                        acc = 0.0
                        for l in range(L):
                            acc += C[k, i, l] * b[j, l]
                        X[i, j] = acc
            for i in range(r):
                for j in range(r):
                    acc = 0.0
                    for l in range(r):
                        acc += X[i, l] * Sinv[l, j]
                    Y[i, j] = acc
            for i in range(r):
                for j in range(i + 1):
                    acc = G[k, i, j] + (1.0 if i == j else 0.0)
                    for l in range(r):
                        acc += Y[i, l] * X[j, l]
                    K[i, j] = acc
            out[k] = _chol_logdet_nb(K, r)


def _logdet_without(C, G, b, Sinv):
    if not HAVE_NUMBA:
        return _logdet_without_np(C, G, b, Sinv)
    out = np.empty(C.shape[0])
    # one thread: 2,000 candidates are ~1 ms, less than the pool's hand-offs cost
    # on a loaded machine (measured 1.3–1.6 s against 1.0 s for a selection)
    _logdet_without_nb(0, C.shape[0], C, np.ascontiguousarray(G), b,
                       np.ascontiguousarray(Sinv), out)
    return out


def _proxy(M, ridge):
    """log det(M + εI) for the rank-deficient start of the greedy phase."""
    L = M.shape[-1]
    return np.linalg.slogdet(M + ridge * np.eye(L))[1]


def select_poses(model, candidates, m, *, index="O1", measure="position",
                 noise_position=5e-5, noise_orientation=None, scale_length=None,
                 compliance_torques=None, compliance_joints=None, extra_columns=None,
                 start=None, rng=None, max_sweeps=10,
                 rank_rtol=DEFAULT_RANK_RTOL) -> PoseSelection:
    """Choose m of N candidate configurations maximising an observability index.

    Parameters
    ----------
    model : KinematicModel
    candidates : ndarray (N, n)  [rad, m]
    m : int — number of configurations to choose.
    index : "O1" … "O5" (calibration.observability).
    measure : "position" | "pose".
    noise_position, noise_orientation, scale_length : row weights and column
        scaling, as in :func:`calibration.identify.identify`.
    compliance_torques : ndarray (N, k), optional  [N·m]
        Drive torques at the candidates; with ``compliance_joints`` (k,) the
        selection works on the augmented stack (compliance columns).
    extra_columns : ndarray (N, rows, k), optional
        Extra columns per candidate (unweighted), scaled by their RMS.
    start : sequence of int, optional
        Initial members (greedy fills up to m, then exchange).
    rng : numpy.random.Generator, optional
        Shuffles the order in which members are offered for exchange in each
        sweep; without it the order is fixed (ascending position).
    max_sweeps : int — cap on exchange sweeps.

    Returns
    -------
    PoseSelection

    >>> from tolerance.kinematics import KinematicModel
    >>> arm = KinematicModel.from_dh([0.3, 0.0], [0.4, 0.3], [np.pi / 2, 0.0])
    >>> cand = np.random.default_rng(1).uniform(-3, 3, (40, 2))
    >>> sel = select_poses(arm, cand, 6)
    >>> sel.indices.size, sel.rank, bool(sel.success)
    (6, 11, True)
    """
    index = _check_index(index)
    m = int(m)
    cand = _Candidates(model, candidates, measure=measure, noise_position=noise_position,
                       noise_orientation=noise_orientation, scale_length=scale_length,
                       compliance_torques=compliance_torques,
                       compliance_joints=compliance_joints, extra_columns=extra_columns,
                       rank_rtol=rank_rtol)
    if not 1 <= m <= cand.N:
        raise ValueError(f"m must be between 1 and the number of candidates ({cand.N}), got {m}")
    if int(max_sweeps) < 0:
        raise ValueError(f"max_sweeps must be ≥ 0, got {max_sweeps}")
    S = [] if start is None else [int(i) for i in np.atleast_1d(start)]
    if len(set(S)) != len(S) or any(not 0 <= i < cand.N for i in S) or len(S) > m:
        raise ValueError(f"start must hold at most m distinct candidate indices in "
                         f"0…{cand.N - 1}, got {S}")
    info = cand.info
    L = cand.L
    M = info[S].sum(0) if S else np.zeros((L, L))
    member = np.zeros(cand.N, bool)
    member[S] = True

    # -- greedy construction ---------------------------------------------------
    # Candidates are scored all at once and the members masked out: copying
    # the free ones' (N, L, L) blocks at every step cost more than scoring.
    while len(S) < m:
        full = bool(S) and np.linalg.eigvalsh(M)[0] > 1e-12 * max(np.trace(M), 1e-300)
        vals = _scores_added(M, cand.B, info, index, len(S) + 1, None) if full \
            else _proxy(M + info, cand.ridge)
        vals = np.where(member, -np.inf, vals)
        best = int(np.argmax(vals))
        S.append(int(best))
        member[best] = True
        M = M + info[best]
    greedy_value = cand.indices_of(S)[index]

    # -- exchange sweeps ---------------------------------------------------------
    current = float(_score(M, index, m))
    sweeps = swaps = 0
    converged = int(max_sweeps) == 0
    for sweeps in range(1, int(max_sweeps) + 1):
        improved = False
        order = np.arange(m) if rng is None else rng.permutation(m)
        ex = _O1Exchange(M, cand.B) if index == "O1" else None
        for j in order:
            if member.all():
                break
            M_minus = M - info[S[j]]
            scores = ex.scores_without(S[j], cand.B, info, m) if ex is not None else \
                _scores_added(M_minus, cand.B, info, index, m, None)
            vals = np.where(member, -np.inf, scores)
            k = int(np.argmax(vals))
            if vals[k] > current * (1.0 + _IMPROVE_RTOL) and vals[k] > current:
                member[S[j]] = False
                member[k] = True
                S[j] = k
                M = M_minus + info[k]
                current = float(vals[k])
                swaps += 1
                improved = True
                if ex is not None:
                    ex = _O1Exchange(M, cand.B)
        M = info[S].sum(0)                    # no drift from the updates
        current = float(_score(M, index, m))
        if not improved:
            converged = True
            break
    idx = np.sort(np.array(S, dtype=int))
    obs = cand.indices_of(idx)
    full_rank = obs["O2"] > rank_rtol
    ok = bool(converged and full_rank)
    if not full_rank:
        msg = f"the {m} selected configurations do not see all {L} identifiable directions"
    elif converged:
        msg = f"no single swap improves {index} ({swaps} swaps in {sweeps} sweeps)"
    else:
        msg = f"stopped after max_sweeps={max_sweeps} with swaps still improving {index}"
    return PoseSelection(indices=idx, index=index, value=float(obs[index]), observability=obs,
                         greedy_value=float(greedy_value), rank=L, m=m, sweeps=sweeps,
                         swaps=swaps, success=ok, message=msg)


def random_poses(n_candidates, m, *, rng, n_sets=None):
    """Indices of m distinct candidates drawn at random (ascending).

    n_candidates : int; m : set size; rng : numpy.random.Generator;
    n_sets : int, optional — several independent sets, shape (n_sets, m).

    >>> random_poses(10, 3, rng=np.random.default_rng(0)).shape
    (3,)
    """
    n_candidates, m = int(n_candidates), int(m)
    if not 1 <= m <= n_candidates:
        raise ValueError(f"m must be between 1 and n_candidates ({n_candidates}), got {m}")
    if n_sets is None:
        return np.sort(rng.choice(n_candidates, m, replace=False))
    return np.stack([np.sort(rng.choice(n_candidates, m, replace=False))
                     for _ in range(int(n_sets))])


def pose_set_indices(model, candidates, sets, *, measure="position", noise_position=5e-5,
                     noise_orientation=None, scale_length=None, compliance_torques=None,
                     compliance_joints=None, extra_columns=None,
                     rank_rtol=DEFAULT_RANK_RTOL):
    """Observability indices (svd) of given sets of candidates, in the same
    scaling and with the same L as :func:`select_poses` uses.

    sets : (n_sets, m) or a list of index arrays. Returns a list of dicts.
    """
    cand = _Candidates(model, candidates, measure=measure, noise_position=noise_position,
                       noise_orientation=noise_orientation, scale_length=scale_length,
                       compliance_torques=compliance_torques,
                       compliance_joints=compliance_joints, extra_columns=extra_columns,
                       rank_rtol=rank_rtol)
    out = []
    for idx in sets:
        idx = np.asarray(idx, dtype=int)
        if idx.ndim != 1 or np.any((idx < 0) | (idx >= cand.N)):
            raise ValueError(f"each set must be a 1-D array of indices in 0…{cand.N - 1}, "
                             f"got {idx!r}")
        out.append(cand.indices_of(idx))
    return out
