"""Tool positions of many robots at shared configurations with the bits of
:meth:`tolerance.kinematics.KinematicModel.positions` (the numpy loop the
population identification's fixed-Jacobian phase has always used), compiled.

The link and joint transforms are the model's own (numpy); the loop over the
factors, from the tool backwards, is written out with the same products and
sums in the same order (no fused multiply-add, no reassociation: numba keeps
IEEE semantics without fastmath), so each position is bit-identical to the
numpy loop's — checked in tests/unit/test_identify_fast.py. About 5× faster
than the numpy loop for 128 robots × 80 configurations (PUMA).
"""
from __future__ import annotations

import numpy as np

from tolerance.jit import HAVE_NUMBA, over_rows

if HAVE_NUMBA:
    from numba import njit

    @njit(cache=True, nogil=True)
    def _positions_rows_nb(a, b, M, J, out):
        """out[s, p] for robots a … b−1: v = t_n; v ← J_i·v (+ t), v ← M_i·v (+ t)."""
        K, P, n = M.shape[1], J.shape[0], J.shape[1]
        for s in range(a, b):
            for p in range(P):
                v0, v1, v2 = M[s, K - 1, 0, 3], M[s, K - 1, 1, 3], M[s, K - 1, 2, 3]
                for i in range(n - 1, -1, -1):
                    Ji, Mi = J[p, i], M[s, i]
                    w0 = Ji[0, 0] * v0 + Ji[0, 1] * v1 + Ji[0, 2] * v2 + Ji[0, 3]
                    w1 = Ji[1, 0] * v0 + Ji[1, 1] * v1 + Ji[1, 2] * v2 + Ji[1, 3]
                    w2 = Ji[2, 0] * v0 + Ji[2, 1] * v1 + Ji[2, 2] * v2 + Ji[2, 3]
                    v0 = Mi[0, 0] * w0 + Mi[0, 1] * w1 + Mi[0, 2] * w2 + Mi[0, 3]
                    v1 = Mi[1, 0] * w0 + Mi[1, 1] * w1 + Mi[1, 2] * w2 + Mi[1, 3]
                    v2 = Mi[2, 0] * w0 + Mi[2, 1] * w1 + Mi[2, 2] * w2 + Mi[2, 3]
                out[s, p, 0] = v0
                out[s, p, 1] = v1
                out[s, p, 2] = v2


class SharedPositions:
    """``model.positions(q, deltas)`` for a fixed q (P, n): the joint
    transforms once, then (S, P, 3) [m] per call."""

    def __init__(self, model, q):
        self.model = model
        self.q = q
        self.J = np.ascontiguousarray(model.joint_transforms(q)) if HAVE_NUMBA else None

    def __call__(self, deltas):
        if not HAVE_NUMBA:
            return self.model.positions(self.q, deltas)
        M = np.ascontiguousarray(self.model.link_transforms(deltas))
        out = np.empty((M.shape[0], self.J.shape[0], 3))
        over_rows(_positions_rows_nb, M.shape[0], M, self.J, out,
                  min_rows=max(1, 4096 // max(self.J.shape[0], 1)))
        return out
