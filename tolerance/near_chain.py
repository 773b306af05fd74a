"""Tool positions of many robots at configurations near shared ones.

A simulated population is commanded to the same configurations q_ref
(P, n); each robot sits a little off them — its drives' deflection and its
encoder error on the true robot, its identified compliance on the
calibrated model (≲ 1e-3 rad). The sines and cosines of q_ref are taken
once per configuration and each robot's from them by the addition theorem
with the series of its small step (`compliance._cos_sin_near`, exact to
double precision below 1/64 rad, libm past it), so a robot-pose costs the
chain's products only: a 3-vector carried from the tool back to the base,
one affine map (As_i·E(δ_i)) and one joint motion (Rodrigues) per link.
The same positions as `KinematicModel.tool_position` to rounding (a few
1e-16 m on a metre-size arm); each robot and pose is computed on its own.
"""
from __future__ import annotations

import numpy as np

from .jit import HAVE_NUMBA, njit

__all__ = ["near_positions"]


if HAVE_NUMBA:
    from .compliance import _cos_sin_near

    @njit(cache=True, nogil=True)
    def _near_positions_nb(a, b, q, th0, c0, s0, M, axes, prismatic, on_z, offsets, out):
        """Robots a … b−1 at q (R, P, n); references th0, c0, s0 (P, n);
        link maps M (R, n + 1, 3, 4); on_z (n,) joints about the local ±z;
        out (R, P, 3)."""
        n = axes.shape[0]
        P = q.shape[1]
        for s in range(a, b):
            for p in range(P):
                v0, v1, v2 = M[s, n, 0, 3], M[s, n, 1, 3], M[s, n, 2, 3]
                for i in range(n - 1, -1, -1):
                    x0, x1, x2 = axes[i, 0], axes[i, 1], axes[i, 2]
                    th = q[s, p, i] + offsets[i]
                    if prismatic[i]:
                        v0, v1, v2 = v0 + x0 * th, v1 + x1 * th, v2 + x2 * th
                    elif on_z[i]:
                        # Rodrigues about (0, 0, ±1) without its zero terms: each
                        # left-out product is ±0, so the same bits
                        c, sn = _cos_sin_near(th, th0[p, i], c0[p, i], s0[p, i])
                        d = (x2 * v2) * (1.0 - c)
                        w0, w1 = -(x2 * v1), x2 * v0
                        v0, v1, v2 = c * v0 + sn * w0, c * v1 + sn * w1, c * v2 + d * x2
                    else:
                        c, sn = _cos_sin_near(th, th0[p, i], c0[p, i], s0[p, i])
                        d = (x0 * v0 + x1 * v1 + x2 * v2) * (1.0 - c)
                        w0 = x1 * v2 - x2 * v1
                        w1 = x2 * v0 - x0 * v2
                        w2 = x0 * v1 - x1 * v0
                        v0, v1, v2 = c * v0 + sn * w0 + d * x0, c * v1 + sn * w1 + d * x1, \
                            c * v2 + sn * w2 + d * x2
                    m = M[s, i]
                    v0, v1, v2 = (m[0, 0] * v0 + m[0, 1] * v1 + m[0, 2] * v2 + m[0, 3],
                                  m[1, 0] * v0 + m[1, 1] * v1 + m[1, 2] * v2 + m[1, 3],
                                  m[2, 0] * v0 + m[2, 1] * v1 + m[2, 2] * v2 + m[2, 3])
                out[s, p, 0], out[s, p, 1], out[s, p, 2] = v0, v1, v2


def near_positions(model, q_ref, q, deltas) -> np.ndarray:
    """Tool positions (R, P, 3) [m] of robots with errors deltas (R, n_params)
    at configurations q (R, P, n) near the shared q_ref (P, n) (any distance
    works; near ones cost no libm call). Without numba: the model's own
    `tool_position`."""
    q = np.ascontiguousarray(q, dtype=float)
    deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
    if not HAVE_NUMBA:
        return model.tool_position(q, deltas[:, None, :], backend="numpy")
    from .jit import POSES_CALL_WORK, over_rows, rows_per_call
    R, P, n = q.shape
    th0 = np.asarray(q_ref, dtype=float) + model.offsets
    M = np.ascontiguousarray(model.link_transforms(deltas)[..., :3, :])      # (R, n+1, 3, 4)
    axes = np.ascontiguousarray(model.axes, dtype=float)
    out = np.empty((R, P, 3))
    over_rows(_near_positions_nb, R, q, np.ascontiguousarray(th0), np.cos(th0), np.sin(th0), M,
              axes, model.prismatic, (axes[:, 0] == 0.0) & (axes[:, 1] == 0.0),
              np.asarray(model.offsets, dtype=float), out, min_rows=max(1, 4096 // max(P, 1)),
              max_rows=rows_per_call(POSES_CALL_WORK, P))
    return out
