"""Observability indices O1–O5 (DOMAIN.md §5) and pose selection.

References: a 6×3 matrix built as U·diag(s)·Vᵀ with known singular values, so
every index is written down by hand from s; pose selection is judged against
random sets of the same size from the same candidates.
"""
from __future__ import annotations

import numpy as np
import pytest

from calibration.identify import scaled_stack
from calibration.observability import indices_from_singular_values, observability_indices
from calibration.poses import pose_set_indices, random_poses, select_poses
from helpers import puma

RTOL = 1e-12       # indices of an exactly built matrix: only rounding (~1e-15) separates them


def _matrix(s, rows=6, seed=0):
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(rows, len(s))))
    V, _ = np.linalg.qr(rng.normal(size=(len(s), len(s))))
    return U @ np.diag(s) @ V.T


def test_indices_of_a_hand_built_matrix():
    A = _matrix([5.0, 2.0, 0.5])                     # 6 rows = 2 position configurations
    got = observability_indices(A)
    want = {"O1": (5.0 * 2.0 * 0.5) ** (1 / 3) / np.sqrt(2),
            "O2": 0.5 / 5.0,
            "O3": 0.5,
            "O4": 0.5 ** 2 / 5.0,
            "O5": 1.0 / (1 / 5.0 + 1 / 2.0 + 1 / 0.5),
            "condition_number": 10.0}
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=RTOL), k
    assert got["rank"] == 3 and got["m"] == 2


def test_rank_and_m_arguments():
    A = _matrix([5.0, 2.0, 0.5])
    got = observability_indices(A, rank=2, m=6)      # e.g. 6 configurations of one row each
    assert got["O1"] == pytest.approx(np.sqrt(10.0) / np.sqrt(6), rel=RTOL)
    assert got["O3"] == pytest.approx(2.0, rel=RTOL)
    assert got["condition_number"] == pytest.approx(2.5, rel=RTOL)
    # Full-pose rows: 6 per configuration → m = 1.
    assert observability_indices(A, rows_per_configuration=6)["m"] == 1


def test_numerical_rank_drops_exact_zeros():
    A = _matrix([3.0, 1.0, 0.0])
    got = observability_indices(A)
    assert got["rank"] == 2
    assert got["O3"] == pytest.approx(1.0, rel=1e-12)


def test_small_singular_value_comes_from_svd_not_from_normal_matrix():
    # σ = (1, 1e-9): svd resolves 1e-9 to ~ε relative; eig(AᵀA) would put it at
    # ~1e-18 ± 1e-16, i.e. lose it entirely.
    A = _matrix([1.0, 1e-9])
    got = observability_indices(A, rank=2)
    assert got["O3"] == pytest.approx(1e-9, rel=1e-5)
    assert got["condition_number"] == pytest.approx(1e9, rel=1e-5)


def test_indices_from_singular_values_any_order():
    a = indices_from_singular_values([0.5, 5.0, 2.0], m=2)
    b = indices_from_singular_values([5.0, 2.0, 0.5], m=2)
    assert a == b


@pytest.mark.parametrize("kwargs, match", [
    (dict(A_scaled=np.zeros((0, 3))), "non-empty 2-D"),
    (dict(A_scaled=np.ones((7, 3))), "not a multiple of rows_per_configuration=3"),
    (dict(A_scaled=np.ones((6, 3)), rank=4), "rank must be between 1 and 3"),
    (dict(A_scaled=np.full((6, 3), np.nan)), "must be finite"),
])
def test_observability_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        observability_indices(**kwargs)


def test_m_must_be_positive():
    with pytest.raises(ValueError, match="m .number of configurations. must be at least 1"):
        indices_from_singular_values([1.0], m=0)


# -- pose selection -----------------------------------------------------------------
MODEL = puma((0.05, 0.03, 0.1))
N_CAND, M_SEL, N_RANDOM = 300, 12, 41


@pytest.fixture(scope="module")
def candidates():
    rng = np.random.default_rng(11)
    lo, hi = MODEL.limits.T
    return rng.uniform(lo, hi, size=(N_CAND, MODEL.n_joints))


@pytest.mark.parametrize("index", ["O1", "O3", "O4"])
def test_selected_set_beats_median_of_random_sets(candidates, index):
    sel = select_poses(MODEL, candidates, M_SEL, index=index, rng=np.random.default_rng(5))
    assert sel.success, sel.message
    assert sel.indices.shape == (M_SEL,) and np.unique(sel.indices).size == M_SEL
    sets = random_poses(N_CAND, M_SEL, rng=np.random.default_rng(6), n_sets=N_RANDOM)
    values = [d[index] for d in pose_set_indices(MODEL, candidates, sets)]
    assert sel.value > np.median(values)
    assert sel.value >= sel.greedy_value * (1 - 1e-12)     # exchange never makes it worse


def test_reported_value_is_svd_of_the_selected_stack(candidates):
    sel = select_poses(MODEL, candidates, M_SEL, index="O1")
    A = scaled_stack(MODEL, candidates[sel.indices]).A
    ref = observability_indices(A, rank=sel.rank)
    assert sel.rank == 27            # PUMA, position, tool point off the last axis
    for k in ("O1", "O2", "O3", "O4", "O5", "condition_number"):
        assert sel.observability[k] == pytest.approx(ref[k], rel=1e-10), k


def test_selection_on_augmented_stack_with_compliance(candidates):
    # Gravity-like drive torques of joints 2 and 3 [N·m] (shape only matters here).
    q = candidates
    tau = np.stack([60 * np.cos(q[:, 1]) + 20 * np.cos(q[:, 1] + q[:, 2]),
                    20 * np.cos(q[:, 1] + q[:, 2])], -1)
    sel = select_poses(MODEL, candidates, M_SEL, compliance_torques=tau,
                       compliance_joints=[1, 2])
    assert sel.rank == 29 and sel.success, sel.message


def test_start_set_and_validation(candidates):
    sel = select_poses(MODEL, candidates, M_SEL, start=list(range(M_SEL)), max_sweeps=0)
    np.testing.assert_array_equal(sel.indices, np.arange(M_SEL))
    with pytest.raises(ValueError, match="index must be one of"):
        select_poses(MODEL, candidates, M_SEL, index="O7")
    with pytest.raises(ValueError, match="m must be between 1 and the number of candidates"):
        select_poses(MODEL, candidates, N_CAND + 1)
    with pytest.raises(ValueError, match="start must hold at most m distinct"):
        select_poses(MODEL, candidates, 3, start=[1, 1])
    with pytest.raises(ValueError, match=r"candidates must have shape \(N, 6\)"):
        select_poses(MODEL, candidates[:, :5], 3)
