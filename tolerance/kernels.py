"""The exact Monte-Carlo kernel: tool position errors of many robots at many
poses, reduced to the per-robot metric and per-pose sums as they are made.

The chain is re-expressed with every joint axis along z (R_a maps z onto a
joint's axis): T = M'_0·Z_1(q_1)·M'_1·…·Z_n(q_n)·M'_n with
M'_i = R_a,iᵀ·As_i·E(δ_i)·R_a,i+1 (per robot, exact) and Z a rotation about z
or a translation along z (per pose). The tool point is carried backwards,
one exact float64 affine map per factor; nothing is linearised.

Two backends give the same figures to rounding: a numba kernel (parallel
over groups of robots, compiled once and cached on disk) and numpy.
Reproducibility: robots are handled in aligned groups of GROUP whose sums are
formed in one fixed order, so results do not depend on chunking or threads.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .jit import HAVE_NUMBA, in_pool, njit, over_rows, prange, resolve_backend
if HAVE_NUMBA:
    from .jit import fma

from .kernelgen import quantisation_errors, specialised_kernel
from .sampling import RobotDraw
from .transforms import rot_x

GROUP = 256          # robots per partial sum; equals propagate.SUM_BLOCK
TILE = 32            # robots per tile: one tile's coefficients stay in L1
METRIC_CODES = {"max": 0, "rms": 1, "p95": 2, "none": 3}
_ROWS_PER_TASK = 1 << 16   # robot-poses below which a range is not split off to a thread
_SLICE_BYTES = 3 << 18     # coefficients per slice of `evaluate_drawn`: within L2 (1.25 MB here)
POSE_LANES = 16            # poses from which grid_poses carries a robot's poses side by side
POSE_BLOCK = 256           # poses at most in one such row



def _rows(kernel, n_rows, *args, min_rows):
    """`jit.over_rows`; in a worker of the pool (a Monte-Carlo chunk) the
    one range it would run there, called directly."""
    if in_pool():
        kernel(0, n_rows, *args)
    else:
        over_rows(kernel, n_rows, *args, min_rows=min_rows)


def _z_to_axis(a):
    """A rotation R with R·e_z = a (a unit)."""
    a = np.asarray(a, dtype=float)
    z = np.array([0.0, 0.0, 1.0])
    c = float(a @ z)
    if c > 1.0 - 1e-15:
        return np.eye(3)
    if c < -1.0 + 1e-15:
        return rot_x(np.pi)
    k = np.cross(z, a)
    k /= np.linalg.norm(k)
    ang = np.arccos(np.clip(c, -1.0, 1.0))
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


class ChainKernel:
    """Constant data of one model for the fast position path."""

    def __init__(self, model, backend: str | None = None, specialise: bool = True):
        n = model.n_joints
        Ra = [np.eye(3)] + [_z_to_axis(model.axes[j]) for j in range(n)] + [np.eye(3)]
        # pre_i = R_a,iᵀ·As_i  (R_a,0 = I), post_i = R_a,i+1 (R_a,n+1 = I)
        self.pre = np.empty((n + 1, 4, 4))
        self.post = np.empty((n + 1, 3, 3))
        for i in range(n + 1):
            pre = np.eye(4)
            pre[:3, :3] = Ra[i].T
            self.pre[i] = pre @ model.shapes[i]
            self.post[i] = Ra[i + 1]
        self.prismatic = np.asarray(model.prismatic, dtype=np.bool_)
        self.offsets = np.asarray(model.offsets, dtype=float)
        self.n_joints = n
        self.n_params = model.n_params
        self.types = "".join("P" if p else "R" for p in self.prismatic)
        # A kernel written out for this joint sequence keeps the point in
        # registers; the generic one is the fallback (and its cross-check).
        self.specialise = specialise
        self._buffers = {}
        self._p0 = None          # (poses, effects, `_pose_set` data) of the last pose set
        self.backend = resolve_backend(backend)

    # -- poses -----------------------------------------------------------------
    def pose_data(self, q):
        """cos, sin of revolute variables and prismatic displacements, (P, n)."""
        qq = np.atleast_2d(np.asarray(q, dtype=float)) + self.offsets
        return (np.ascontiguousarray(np.cos(qq)), np.ascontiguousarray(np.sin(qq)),
                np.ascontiguousarray(qq))

    def _buffer(self, name, shape):
        """A scratch array kept for the next call of the same shape (the
        coefficients returned are valid until then)."""
        key = (name, tuple(shape), threading.get_ident())     # chunks run on several threads
        buf = self._buffers.get(key)
        if buf is None:
            if len(self._buffers) > 16:      # chunk sizes vary little: keep it bounded
                self._buffers.clear()
            buf = self._buffers[key] = np.empty(shape)
        return buf

    # -- robots ----------------------------------------------------------------
    def coefficients(self, deltas, *, reuse: bool = True):
        """M'_i of each robot as (n_tiles, n+1, 12, TILE): R row-major, then t.

        reuse : fill buffers kept from the last call of this shape (then the
            result is valid until the next such call) instead of new arrays.
        """
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        S = deltas.shape[0]
        n_tiles = -(-S // TILE)
        if self.backend == "numba":
            # The buffer is kept between chunks: fresh multi-megabyte arrays
            # cost more in page faults than the arithmetic that fills them.
            C = self._buffer("C", (n_tiles, self.n_joints + 1, 12, TILE)) if reuse else \
                np.empty((n_tiles, self.n_joints + 1, 12, TILE))
            over_rows(_coefficients_nb, n_tiles, np.ascontiguousarray(deltas), self.pre,
                      self.post, C, min_rows=64)
            return C
        padded = np.zeros((n_tiles * TILE, self.n_params))
        padded[:S] = deltas
        return _coefficients_np(padded, self.pre, self.post, n_tiles)

    def drawn_coefficients(self, draw: RobotDraw, start: int, stop: int):
        """`coefficients` of robots start … stop−1 of `draw` (numba backend),
        the same bits as those of their δ from `draw_inputs` and `to_deltas`;
        valid until the next call of this shape in this thread."""
        S = stop - start
        n_tiles = -(-S // TILE)
        C = self._buffer("C", (n_tiles, self.n_joints + 1, 12, TILE))
        _rows(_drawn_coefficients_nb, n_tiles, int(start), S, self.pre, self.post, C,
              *draw.args, min_rows=64)
        return C

    def evaluate(self, q, deltas, metric: str = "max", want_norms: bool = False, *,
                 effects=None, robot0: int = 0):
        """Reduce robots × poses; see `ChunkStats` for what comes back.

        q : (P, n) commanded (= read) joint values; the nominal model's tool
            positions there are the reference.
        effects : JointEffects or None — the real robot's link values after
            drive deflection, the bearing tilt, encoder quantisation.
        robot0 : global index of the first robot (keys the quantisation draws).
        """
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        return self._evaluate(q, self.coefficients(deltas), deltas.shape[0], metric, want_norms,
                              effects, robot0)

    def evaluate_drawn(self, q, draw: RobotDraw, start: int, stop: int, metric: str = "max",
                       want_norms: bool = False, *, effects=None):
        """`evaluate` of robots start … stop−1 of `draw` (numba backend): the
        same figures as evaluate(q, their δ, robot0=start).

        Slice by slice of whole groups whose coefficients stay in L2 between
        the pass that makes them and the chain kernel (1,280 robots per slice
        against 5,120: 104 against 112 CPU-ms for 1e5 x 100 on the PUMA)."""
        S = stop - start
        pose, actual, p0, RT, res, key = self._pose_set(q, effects)
        store = want_norms or metric == "p95"
        P = pose[0].shape[0]
        out = _chunk_stats(S, P, store)
        step = max(GROUP, _SLICE_BYTES // (96 * (self.n_joints + 1)) // GROUP * GROUP)
        fn = self._generated(effects) if in_pool() else None
        for a in range(0, S, step):
            b = min(S, a + step)
            g0, g1 = a // GROUP, -(-b // GROUP)
            if fn is not None:
                # in a worker of the pool: the two compiled passes called
                # directly (what `_rows` and `_run` would call), without
                # their per-call checks — a few µs a slice, ~100 slices a run
                n_tiles = -(-(b - a) // TILE)
                C = self._buffer("C", (n_tiles, self.n_joints + 1, 12, TILE))
                _drawn_coefficients_nb(0, n_tiles, int(start + a), b - a, self.pre, self.post, C,
                                       *draw.args)
                fn(0, g1 - g0, C, *actual, p0, METRIC_CODES[metric], b - a, store,
                   out.metric[a:b], out.norms[a:b] if store else out.norms, out.s1[g0:g1],
                   out.s2[g0:g1], out.s4[g0:g1], out.mx[g0:g1], RT, res, key, int(start + a))
                continue
            part = ChunkStats(out.metric[a:b], out.s1[g0:g1], out.s2[g0:g1], out.s4[g0:g1],
                              out.mx[g0:g1], out.norms[a:b] if store else out.norms)
            self._run(self.drawn_coefficients(draw, start + a, start + b), actual, p0, b - a,
                      metric, store, effects, start + a, prepared=(RT, res, key), out=part)
        if metric == "p95":
            out.metric[:] = np.percentile(out.norms, 95, axis=1)
        if not want_norms:
            out.norms = None
        return out

    def _evaluate(self, q, C, S, metric, want_norms, effects, robot0):
        pose, actual, p0, RT, res, key = self._pose_set(q, effects)
        out = self._run(C, actual, p0, S, metric, want_norms or metric == "p95", effects, robot0,
                        prepared=(RT, res, key))
        if metric == "p95":
            out.metric[:] = np.percentile(out.norms, 95, axis=1)
        if not want_norms:
            out.norms = None
        return out

    def _pose_set(self, q, effects):
        """What the chunks of one pose set share, made once: the poses' and
        the real robot's pose data, the nominal positions p0, the kernel's
        tilt, quanta and key."""
        qb = np.ascontiguousarray(q, dtype=float).tobytes()
        cached = self._p0
        if cached is not None and cached[0] == qb and cached[1] is effects:
            return cached[2]
        pose = self.pose_data(q)
        P = pose[0].shape[0]
        # The nominal positions go through the very same arithmetic as the
        # robots, so that zero errors give exactly zero.
        # With effects, the nominal goes through the robots' compiled variant
        # with no tilt and no quantum (the same bits as the variant without
        # them, tested): one chain kernel compiled, not two.
        variant = None if effects is None else \
            (effects.tilt is not None, effects.quantised_joints)
        nominal = self._run(self.coefficients(np.zeros((1, self.n_params)), reuse=False),
                            pose, np.zeros((P, 3)), 1, "none", False, None, 0, variant=variant)
        p0 = np.ascontiguousarray(nominal.s1[0])
        actual = self.pose_data(effects.q_actual) if effects is not None else pose
        data = (pose, actual, p0) + self._kernel_inputs(P, effects)
        self._p0 = (qb, effects, data)       # effects held: its identity stays its own
        return data

    def _kernel_inputs(self, P, effects, variant=None):
        """RT (P or 1, 9), resolutions (n,) and the key of the generated kernel."""
        tilt = effects is not None and effects.tilt is not None
        quant = effects.quantised_joints if effects is not None else ()
        if variant is not None:
            tilt, quant = variant
        if effects is not None and effects.tilt is not None:
            RT = effects.tilt.reshape(P, 9)
        else:
            RT = np.tile(np.eye(3).reshape(1, 9), (P if tilt else 1, 1))
        res = effects.resolution if effects is not None and quant else np.zeros(self.n_joints)
        key = np.uint64(effects.key if effects is not None else 0)
        return np.ascontiguousarray(RT), np.ascontiguousarray(res, dtype=float), key

    def _generated(self, effects):
        """The generated kernel `_run` runs for these effects (None if there
        is none: the numpy backend, specialise=False, no cache folder)."""
        if self.backend != "numba" or not self.specialise:
            return None
        tilt = effects is not None and effects.tilt is not None
        quant = effects.quantised_joints if effects is not None else ()
        return specialised_kernel(self.types, TILE, GROUP, tilt, quant)

    def _run(self, C, pose, p0, S, metric, store, effects, robot0, variant=None, prepared=None,
             out=None):
        """variant : (tilt, quantised joints) of the compiled kernel to run
        without effects (identity tilt, zero quanta), or None: the effects'.
        prepared : `_kernel_inputs` of these effects, if made already.
        out : the `_chunk_stats` to fill (new ones if None)."""
        cs, sn, lin = pose
        P = cs.shape[0]
        G = -(-S // GROUP)
        out = out if out is not None else _chunk_stats(S, P, store)
        code = METRIC_CODES[metric]
        tilt = effects is not None and effects.tilt is not None
        quant = effects.quantised_joints if effects is not None else ()
        if variant is not None:
            tilt, quant = variant
        if self.backend == "numba":
            fn = specialised_kernel(self.types, TILE, GROUP, tilt, quant) if self.specialise else None
            if fn is not None:
                RT, res, key = prepared or self._kernel_inputs(P, effects, variant)
                _rows(fn, G, C, cs, sn, lin, p0, code, S, store,
                      out.metric, out.norms, out.s1, out.s2, out.s4, out.mx, RT, res, key,
                      int(robot0), min_rows=max(1, _ROWS_PER_TASK // (GROUP * P)))
                return out
            if effects is None:
                _chain_stats_nb(C, cs, sn, lin, self.prismatic, p0, code, S, store,
                                out.metric, out.norms, out.s1, out.s2, out.s4, out.mx)
                return out
        _chain_stats_np(C, cs, sn, lin, self.prismatic, p0, code, S, store, out,
                        effects=effects, robot0=robot0)
        return out

    def positions_from(self, C, cs, sn, lin):
        """Positions (S_pad, P, 3) from coefficients, numpy (for p0 and tests).

        cs, sn, lin : (P, n) per pose, or (S_pad, P, n) per robot and pose.
        """
        n = self.n_joints
        Cr = np.moveaxis(C, 3, 1).reshape(-1, n + 1, 12)      # (S_pad, n+1, 12)
        col = lambda a, i: a[None, :, i] if a.ndim == 2 else a[..., i]
        v = np.broadcast_to(Cr[:, None, n, 9:12], (Cr.shape[0], cs.shape[-2], 3)).copy()
        for i in range(n - 1, -1, -1):
            if self.prismatic[i]:
                v[..., 2] += col(lin, i)
            else:
                c, s = col(cs, i), col(sn, i)
                x, y = v[..., 0].copy(), v[..., 1].copy()
                v[..., 0] = c * x - s * y
                v[..., 1] = s * x + c * y
            R = Cr[:, None, i, :9].reshape(Cr.shape[0], 1, 3, 3)
            t = Cr[:, None, i, 9:12]
            v = (R[..., :, 0] * v[..., None, 0] + R[..., :, 1] * v[..., None, 1]
                 + R[..., :, 2] * v[..., None, 2]) + t
        return v

    def grid_poses(self, q, deltas, poses: bool = True):
        """Tool poses (S, P, 4, 4), or with poses=False tool positions
        (S, P, 3) [m], of S robots at shared configurations q (P, n) or at
        their own, q (S, P, n): the compiled chain (numba backend only). A
        robot's result does not depend on the robots sharing the call."""
        if self.backend != "numba":
            raise ValueError("grid_poses runs on the numba backend")
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        S = deltas.shape[0]
        q = np.asarray(q, dtype=float)
        cs, sn, lin = (a.reshape(-1, q.shape[-2], self.n_joints) for a in self.pose_data(
            q.reshape(-1, self.n_joints)))
        P = cs.shape[1]
        C = self.coefficients(deltas, reuse=False)
        out = np.empty((S, P, 16 if poses else 3))
        # one kernel for every chain (a kernel generated per joint sequence
        # measured no faster here, and would compile for each new chain);
        # from POSE_LANES poses on the poses are the vector lanes, below the
        # robots of a tile (same products either way, so the same bits)
        if P >= POSE_LANES:
            # blocks of at most POSE_BLOCK poses, each robot's blocks rows of
            # their own: the lanes stay in cache and one robot at many poses
            # spreads over the threads; the padding poses (cos 1, sin 0) are
            # computed and not written
            nb = -(-P // POSE_BLOCK)
            B = -(-P // nb)
            Q, n = cs.shape[0], self.n_joints
            pad = lambda a, v: np.concatenate([a, np.full((Q, nb * B - P, n), v)], axis=1)
            blocks = lambda a: np.swapaxes(a.reshape(Q, nb, B, n), 2, 3)     # (Q, nb, n, B)
            cssn = np.empty((Q, nb, n, 2 * B))                       # C order: the kernel's layout
            cssn[..., :B], cssn[..., B:] = blocks(pad(cs, 1.0)), blocks(pad(sn, 0.0))
            cssn[:, :, self.prismatic, :B], cssn[:, :, self.prismatic, B:] = 1.0, 0.0
            over_rows(_grid_poses_robots_nb, S * nb, C, cssn,
                      np.ascontiguousarray(blocks(pad(lin, 0.0))), self.prismatic, S, P,
                      bool(poses), out, min_rows=max(1, 16384 // B))
        else:
            over_rows(_grid_poses_rows_nb, C.shape[0], C, cs, sn, lin, self.prismatic, S,
                      bool(poses), out, min_rows=max(1, 16384 // (TILE * P)))
        return out.reshape(S, P, 4, 4) if poses else out

    def positions(self, q, deltas):
        """Tool positions (S, P, 3) [m] through the kernel's factorisation."""
        deltas = np.atleast_2d(deltas)
        return self.positions_from(self.coefficients(deltas), *self.pose_data(q))[:deltas.shape[0]]


def _chunk_stats(S, P, store):
    G = -(-S // GROUP)
    return ChunkStats(metric=np.empty(S), s1=np.zeros((G, P, 3)), s2=np.zeros((G, P)),
                      s4=np.zeros((G, P)), mx=np.zeros((G, P)),
                      norms=np.empty((S, P)) if store else np.empty((1, 1)))


class ChunkStats:
    """metric (S,) per-robot metric [m]; s1 (G, P, 3) group sums of dp;
    s2, s4 (G, P) group sums of |dp|², |dp|⁴; mx (G, P) group max of |dp|;
    norms (S, P) |dp| when asked for."""

    def __init__(self, metric, s1, s2, s4, mx, norms):
        self.metric, self.s1, self.s2, self.s4, self.mx, self.norms = metric, s1, s2, s4, mx, norms


# -- numpy backend --------------------------------------------------------------
def _rxyz_np(al, be, ga):
    ca, sa, cb, sb, cg, sg = np.cos(al), np.sin(al), np.cos(be), np.sin(be), np.cos(ga), np.sin(ga)
    return np.stack([
        np.stack([cb * cg, -cb * sg, sb], -1),
        np.stack([sa * sb * cg + ca * sg, ca * cg - sa * sb * sg, -sa * cb], -1),
        np.stack([-ca * sb * cg + sa * sg, sa * cg + ca * sb * sg, ca * cb], -1)], -2)


def _coefficients_np(deltas, pre, post, n_tiles):
    n1 = pre.shape[0]
    d = deltas.reshape(-1, n1, 6)
    ER = _rxyz_np(d[..., 0], d[..., 1], d[..., 2])               # (S, n+1, 3, 3)
    R = pre[None, :, :3, :3] @ ER @ post[None]
    t = np.einsum("ijk,sik->sij", pre[:, :3, :3], d[..., 3:]) + pre[None, :, :3, 3]
    C = np.concatenate([R.reshape(-1, n1, 9), t], -1)             # (S, n+1, 12)
    return np.ascontiguousarray(np.moveaxis(C.reshape(n_tiles, TILE, n1, 12), 1, 3))


def _chain_stats_np(C, cs, sn, lin, prismatic, p0, code, S, store, out, *, effects=None,
                    robot0=0):
    kern = ChainKernel.__new__(ChainKernel)
    kern.n_joints, kern.prismatic = C.shape[1] - 1, prismatic
    P = cs.shape[0]
    for g in range(out.s1.shape[0]):
        t0, t1 = g * (GROUP // TILE), min(C.shape[0], (g + 1) * (GROUP // TILE))
        pose = (cs, sn, lin)
        if effects is not None and effects.quantised_joints:
            robots = robot0 + np.arange(t0 * TILE, t1 * TILE)
            e = quantisation_errors(effects.key, robots, P, kern.n_joints, effects.resolution)
            qq = np.arctan2(sn, cs)[None] + e               # angles of revolute joints
            qq = np.where(prismatic, lin[None] + e, qq)
            pose = (np.cos(qq), np.sin(qq), qq)
        pos = kern.positions_from(C[t0:t1], *pose)
        if effects is not None and effects.tilt is not None:
            R = effects.tilt[None]                          # (1, P, 3, 3)
            pos = (R[..., :, 0] * pos[..., None, 0] + R[..., :, 1] * pos[..., None, 1]
                   + R[..., :, 2] * pos[..., None, 2])
        dp = pos - p0                                       # (rows, P, 3)
        rows = min(S, t1 * TILE) - t0 * TILE
        dp = dp[:rows]
        sq = dp[..., 0] * dp[..., 0] + dp[..., 1] * dp[..., 1] + dp[..., 2] * dp[..., 2]
        r0 = t0 * TILE
        if code == 0:
            out.metric[r0:r0 + rows] = np.sqrt(sq.max(axis=1))
        elif code == 1:
            out.metric[r0:r0 + rows] = np.sqrt(np.cumsum(sq, axis=1)[:, -1] / P)
        if store:
            out.norms[r0:r0 + rows] = np.sqrt(sq)
        out.s1[g] = np.cumsum(dp, axis=0)[-1]
        out.s2[g] = np.cumsum(sq, axis=0)[-1]
        out.s4[g] = np.cumsum(sq * sq, axis=0)[-1]
        out.mx[g] = np.sqrt(sq.max(axis=0))


@dataclass(frozen=True, eq=False)
class JointEffects:
    """What the real robot adds to its geometry at each pose (DOMAIN.md §3, §5).

    q_actual : (P, n) link values after the drives' deflection under gravity
        and payload [rad, m] (the commanded values minus φ(τ)).
    tilt : (P, 3, 3) or None — rotation of the arm about the mounting origin
        (base bearing under the overturning moment).
    resolution : (n,) or None — encoder quantum per joint (0: no encoder);
        each (robot, pose, joint) reads within ±quantum/2, uniformly.
    key : keys the quantisation draws (seed and stream).
    """
    q_actual: np.ndarray
    tilt: Optional[np.ndarray] = None
    resolution: Optional[np.ndarray] = None
    key: int = 0

    @property
    def quantised_joints(self) -> tuple:
        if self.resolution is None:
            return ()
        return tuple(int(j) for j in np.flatnonzero(np.asarray(self.resolution) > 0))


# -- numba backend --------------------------------------------------------------
_SMALL = 1.0 / 64.0      # below it the Taylor series is exact to double precision


if HAVE_NUMBA:
    from .sampling import tile_deltas_nb

    @njit(cache=True, nogil=True, inline="always")
    def _sin_series(a):
        a2 = a * a
        return a + a * a2 * (-1.6666666666666666e-01 + a2 * (8.3333333333333333e-03
               + a2 * (-1.9841269841269841e-04 + a2 * (2.7557319223985891e-06
               + a2 * (-2.5052108385441719e-08 + a2 * 1.6059043836821615e-10)))))

    @njit(cache=True, nogil=True, inline="always")
    def _cos_series(a):
        a2 = a * a
        return 1.0 + a2 * (-0.5 + a2 * (4.1666666666666667e-02 + a2 * (-1.3888888888888889e-03
               + a2 * (2.4801587301587302e-05 + a2 * (-2.7557319223985891e-07
               + a2 * 2.0876756987868099e-09)))))

    @njit(cache=True, nogil=True, fastmath={"contract"})
    def _small_sincos_nb(x, c, s):
        """sin and cos of error angles: the angles of tolerances are tiny, and
        for |x| < 1/64 the series to x¹³ is exact to double precision (the
        next term is below 1e-27·|x|); the rare larger ones go to libm."""
        for i in range(x.size):
            if abs(x[i]) < _SMALL:
                s[i] = _sin_series(x[i])
                c[i] = _cos_series(x[i])
            else:
                s[i] = np.sin(x[i])
                c[i] = np.cos(x[i])

    @njit(cache=True, nogil=True, fastmath={"contract"})
    def _tile_coefficients_nb(t, dT, pre, post, C):
        """M'_i = pre_i·E(δ_i)·post_i of tile t from its robots' δ by
        parameter, dT (n_params, TILE) (zeros past the last robot). sin/cos
        of the error angles as in `_small_sincos_nb`, lane by lane so that
        the loop vectorises."""
        n1 = pre.shape[0]
        cs = np.empty((3, TILE))
        sn = np.empty((3, TILE))
        E = np.empty((9, TILE))
        for i in range(n1):
            ang = dT[6 * i:6 * i + 3]
            tr = dT[6 * i + 3:6 * i + 6]
            for k in range(3):
                big = False
                for l in range(TILE):
                    sn[k, l] = _sin_series(ang[k, l])
                    cs[k, l] = _cos_series(ang[k, l])
                    big |= abs(ang[k, l]) >= _SMALL
                if big:         # rare: tolerances of a few arcmin at most
                    for l in range(TILE):
                        if abs(ang[k, l]) >= _SMALL:
                            sn[k, l] = np.sin(ang[k, l])
                            cs[k, l] = np.cos(ang[k, l])
            for l in range(TILE):
                ca, cb, cg = cs[0, l], cs[1, l], cs[2, l]
                sa, sb, sg = sn[0, l], sn[1, l], sn[2, l]
                E[0, l], E[1, l], E[2, l] = cb * cg, -cb * sg, sb
                E[3, l], E[4, l], E[5, l] = sa * sb * cg + ca * sg, ca * cg - sa * sb * sg, -sa * cb
                E[6, l], E[7, l], E[8, l] = -ca * sb * cg + sa * sg, sa * cg + ca * sb * sg, ca * cb
            Ci = C[t, i]
            o00, o01, o02 = post[i, 0, 0], post[i, 0, 1], post[i, 0, 2]
            o10, o11, o12 = post[i, 1, 0], post[i, 1, 1], post[i, 1, 2]
            o20, o21, o22 = post[i, 2, 0], post[i, 2, 1], post[i, 2, 2]
            for r in range(3):
                q0, q1, q2, q3 = pre[i, r, 0], pre[i, r, 1], pre[i, r, 2], pre[i, r, 3]
                for l in range(TILE):
                    Ci[9 + r, l] = (q0 * tr[0, l] + q1 * tr[1, l] + q2 * tr[2, l]) + q3
                for l in range(TILE):
                    a0 = q0 * E[0, l] + q1 * E[3, l] + q2 * E[6, l]
                    a1 = q0 * E[1, l] + q1 * E[4, l] + q2 * E[7, l]
                    a2 = q0 * E[2, l] + q1 * E[5, l] + q2 * E[8, l]
                    Ci[3 * r, l] = a0 * o00 + a1 * o10 + a2 * o20
                    Ci[3 * r + 1, l] = a0 * o01 + a1 * o11 + a2 * o21
                    Ci[3 * r + 2, l] = a0 * o02 + a1 * o12 + a2 * o22

    @njit(cache=True, nogil=True)
    def _coefficients_nb(a, b, deltas, pre, post, C):
        """`_tile_coefficients_nb` of tiles a … b−1 of the robots' δ (S, n_params)."""
        S, n_par = deltas.shape
        dT = np.empty((n_par, TILE))
        for t in range(a, b):
            valid = min(TILE, S - t * TILE)
            dT[:, valid:] = 0.0
            for l in range(valid):
                for j in range(n_par):
                    dT[j, l] = deltas[t * TILE + l, j]
            _tile_coefficients_nb(t, dT, pre, post, C)

    @njit(cache=True, nogil=True)
    def _drawn_coefficients_nb(a, b, start, S, pre, post, C, *draw):
        """`_coefficients_nb` of robots start … start+S−1 drawn tile by tile
        (`sampling.RobotDraw`): each robot's δ is made where it is used instead
        of passing through three chunk-sized arrays (input by input across
        the tile, `sampling.tile_deltas_nb`). Its on-disk cache holds
        the compiled draws of sampling.py and deviates.py but is refreshed
        only when this file changes (numba keys it on this file): after an
        edit there, clear the cache (test_robots_drawn_tile_by_tile… fails)."""
        dT = np.empty((6 * pre.shape[0], TILE))
        for t in range(a, b):
            valid = min(TILE, S - t * TILE)
            dT[:, valid:] = 0.0
            tile_deltas_nb(start + t * TILE, valid, dT, *draw)
            _tile_coefficients_nb(t, dT, pre, post, C)

    # 'contract' lets LLVM fuse a·b + c into one FMA (one rounding instead of
    # two): still exact float64 arithmetic, and every robot of a tile takes
    # the same vector path, so results stay independent of chunking.
    @njit(cache=True, parallel=True, nogil=True, fastmath={"contract"})
    def _chain_stats_nb(C, cs, sn, lin, prismatic, p0, code, S, store,
                        metric, norms, s1, s2, s4, mx):
        n_tiles, n1 = C.shape[0], C.shape[1]
        n = n1 - 1
        P = cs.shape[0]
        tpg = GROUP // TILE
        G = s1.shape[0]
        for g in prange(G):
            vx = np.empty(TILE)
            vy = np.empty(TILE)
            vz = np.empty(TILE)
            sq = np.empty(TILE)
            acc = np.empty(TILE)
            for t in range(g * tpg, min(n_tiles, (g + 1) * tpg)):
                valid = min(TILE, S - t * TILE)
                acc[:] = 0.0
                for p in range(P):
                    for l in range(TILE):
                        vx[l] = C[t, n, 9, l]
                        vy[l] = C[t, n, 10, l]
                        vz[l] = C[t, n, 11, l]
                    for i in range(n - 1, -1, -1):
                        if prismatic[i]:
                            dz = lin[p, i]
                            for l in range(TILE):
                                vz[l] += dz
                        else:
                            c, s = cs[p, i], sn[p, i]
                            for l in range(TILE):
                                x, y = vx[l], vy[l]
                                vx[l] = c * x - s * y
                                vy[l] = s * x + c * y
                        for l in range(TILE):
                            x, y, z = vx[l], vy[l], vz[l]
                            vx[l] = C[t, i, 0, l] * x + C[t, i, 1, l] * y + C[t, i, 2, l] * z + C[t, i, 9, l]
                            vy[l] = C[t, i, 3, l] * x + C[t, i, 4, l] * y + C[t, i, 5, l] * z + C[t, i, 10, l]
                            vz[l] = C[t, i, 6, l] * x + C[t, i, 7, l] * y + C[t, i, 8, l] * z + C[t, i, 11, l]
                    px, py, pz = p0[p, 0], p0[p, 1], p0[p, 2]
                    for l in range(TILE):
                        vx[l] -= px
                        vy[l] -= py
                        vz[l] -= pz
                        sq[l] = vx[l] * vx[l] + vy[l] * vy[l] + vz[l] * vz[l]
                    if code == 0:
                        for l in range(TILE):
                            acc[l] = max(acc[l], sq[l])
                    elif code == 1:
                        for l in range(TILE):
                            acc[l] += sq[l]
                    m = mx[g, p]
                    for l in range(valid):
                        s1[g, p, 0] += vx[l]
                        s1[g, p, 1] += vy[l]
                        s1[g, p, 2] += vz[l]
                        s2[g, p] += sq[l]
                        s4[g, p] += sq[l] * sq[l]
                        m = max(m, sq[l])
                        if store:
                            norms[t * TILE + l, p] = np.sqrt(sq[l])
                    mx[g, p] = m
                for l in range(valid):
                    if code == 0:
                        metric[t * TILE + l] = np.sqrt(acc[l])
                    elif code == 1:
                        metric[t * TILE + l] = np.sqrt(acc[l] / P)
            for p in range(P):
                mx[g, p] = np.sqrt(mx[g, p])


    @njit(cache=True, nogil=True, fastmath={"contract"})
    def _grid_poses_rows_nb(a, b, C, cs, sn, lin, prismatic, S, rot, out):
        """Tool positions out (S, P, 3), or with rot the poses out (S, P, 16)
        (4×4 row-major), of the robots of tiles a … b−1 at P poses, shared
        (cs (1, P, n)) or per robot (cs (S, P, n)): the chain from the tool
        backwards as in `_chain_stats_nb`, the rotation's columns carried like
        the point."""
        n = C.shape[1] - 1
        P = cs.shape[1]
        shared = cs.shape[0] == 1
        v = np.empty((12, TILE))        # t, then the columns of R
        cl = np.empty(TILE)
        sl = np.empty(TILE)
        zl = np.empty(TILE)
        nv = 12 if rot else 3
        for t in range(a, b):
            valid = min(TILE, S - t * TILE)
            for p in range(P):
                for l in range(TILE):
                    v[0, l] = C[t, n, 9, l]
                    v[1, l] = C[t, n, 10, l]
                    v[2, l] = C[t, n, 11, l]
                if rot:
                    for c in range(3):
                        for r in range(3):
                            for l in range(TILE):
                                v[3 + 3 * c + r, l] = C[t, n, 3 * r + c, l]
                for i in range(n - 1, -1, -1):
                    if shared:
                        for l in range(TILE):
                            cl[l] = cs[0, p, i]
                            sl[l] = sn[0, p, i]
                            zl[l] = lin[0, p, i]
                    else:
                        for l in range(TILE):
                            s = min(t * TILE + l, S - 1)
                            cl[l] = cs[s, p, i]
                            sl[l] = sn[s, p, i]
                            zl[l] = lin[s, p, i]
                    if prismatic[i]:
                        for l in range(TILE):
                            v[2, l] += zl[l]
                            sl[l] = 0.0
                            cl[l] = 1.0
                    # Z_i, then M'_i: on the point, then on the columns of R
                    for l in range(TILE):
                        x0, y0, z = v[0, l], v[1, l], v[2, l]
                        x = cl[l] * x0 - sl[l] * y0
                        y = sl[l] * x0 + cl[l] * y0
                        v[0, l] = C[t, i, 0, l] * x + C[t, i, 1, l] * y + C[t, i, 2, l] * z \
                            + C[t, i, 9, l]
                        v[1, l] = C[t, i, 3, l] * x + C[t, i, 4, l] * y + C[t, i, 5, l] * z \
                            + C[t, i, 10, l]
                        v[2, l] = C[t, i, 6, l] * x + C[t, i, 7, l] * y + C[t, i, 8, l] * z \
                            + C[t, i, 11, l]
                    for k in range(3, nv, 3):
                        for l in range(TILE):
                            x0, y0, z = v[k, l], v[k + 1, l], v[k + 2, l]
                            x = cl[l] * x0 - sl[l] * y0
                            y = sl[l] * x0 + cl[l] * y0
                            v[k, l] = C[t, i, 0, l] * x + C[t, i, 1, l] * y + C[t, i, 2, l] * z
                            v[k + 1, l] = C[t, i, 3, l] * x + C[t, i, 4, l] * y \
                                + C[t, i, 5, l] * z
                            v[k + 2, l] = C[t, i, 6, l] * x + C[t, i, 7, l] * y \
                                + C[t, i, 8, l] * z
                for l in range(valid):
                    s = t * TILE + l
                    if rot:
                        for r in range(3):
                            for c in range(3):
                                out[s, p, 4 * r + c] = v[3 + 3 * c + r, l]
                            out[s, p, 4 * r + 3] = v[r, l]
                            out[s, p, 12 + r] = 0.0
                        out[s, p, 15] = 1.0
                    else:
                        for r in range(3):
                            out[s, p, r] = v[r, l]


    @njit(cache=True, nogil=True)
    def _zm_poses(c, cssn, qi, k, i, B, x, y, z, point):
        """Z_i (cos, sin of B poses in cssn[qi, k, i, :B], [B:]), then M'_i (its
        12 coefficients c of one robot) on one vector at every pose: the FMAs
        that 'contract' makes of `_grid_poses_rows_nb` (tested equal bit for
        bit), written out so that they do not depend on the shape LLVM gives
        the loop. cos and sin share one array so that LLVM's run-time alias
        checks stay few enough for it to vectorise the loop."""
        for p in range(B):
            x0, y0, z0 = x[p], y[p], z[p]
            cq, sq = cssn[qi, k, i, p], cssn[qi, k, i, B + p]
            xr = fma(cq, x0, -(sq * y0))
            yr = fma(cq, y0, sq * x0)
            x1 = fma(c[2], z0, fma(c[0], xr, c[1] * yr))
            y1 = fma(c[5], z0, fma(c[3], xr, c[4] * yr))
            z1 = fma(c[8], z0, fma(c[6], xr, c[7] * yr))
            if point:
                x1 += c[9]
                y1 += c[10]
                z1 += c[11]
            x[p], y[p], z[p] = x1, y1, z1

    @njit(cache=True, nogil=True)
    def _grid_poses_robots_nb(a, b, C, cssn, lin, prismatic, S, P, rot, out):
        """`_grid_poses_rows_nb` for rows a … b−1, row r robot r // nb at its
        block of poses r % nb, the poses side by side: cssn (1 or S, nb, n,
        2B) cos then sin of the joint angles (1 and 0 for a prismatic joint
        and past the last pose), lin (1 or S, nb, n, B). The same products on
        the same numbers, so the same bits; the vectorised loops run over a
        block's B poses (the tile kernel's 32 lanes in scalar code measured
        1.3–1.5× slower at 100 poses) and a robot's poses are written one
        after the other."""
        n = C.shape[1] - 1
        nb, B = lin.shape[1], lin.shape[3]
        px, py, pz = np.empty(B), np.empty(B), np.empty(B)
        ax, ay, az = np.empty(B), np.empty(B), np.empty(B)     # columns of R
        bx, by, bz = np.empty(B), np.empty(B), np.empty(B)
        cx, cy, cz = np.empty(B), np.empty(B), np.empty(B)
        for row in range(a, b):
            s, k = row // nb, row % nb
            t, l = s // TILE, s % TILE
            qi = 0 if lin.shape[0] == 1 else s
            px[:] = C[t, n, 9, l]
            py[:] = C[t, n, 10, l]
            pz[:] = C[t, n, 11, l]
            if rot:
                ax[:], ay[:], az[:] = C[t, n, 0, l], C[t, n, 3, l], C[t, n, 6, l]
                bx[:], by[:], bz[:] = C[t, n, 1, l], C[t, n, 4, l], C[t, n, 7, l]
                cx[:], cy[:], cz[:] = C[t, n, 2, l], C[t, n, 5, l], C[t, n, 8, l]
            for i in range(n - 1, -1, -1):
                if prismatic[i]:
                    for p in range(B):
                        pz[p] += lin[qi, k, i, p]
                # a tuple: values in registers, which no store of the loops can alias
                c = (C[t, i, 0, l], C[t, i, 1, l], C[t, i, 2, l], C[t, i, 3, l],
                     C[t, i, 4, l], C[t, i, 5, l], C[t, i, 6, l], C[t, i, 7, l],
                     C[t, i, 8, l], C[t, i, 9, l], C[t, i, 10, l], C[t, i, 11, l])
                _zm_poses(c, cssn, qi, k, i, B, px, py, pz, True)
                if rot:
                    _zm_poses(c, cssn, qi, k, i, B, ax, ay, az, False)
                    _zm_poses(c, cssn, qi, k, i, B, bx, by, bz, False)
                    _zm_poses(c, cssn, qi, k, i, B, cx, cy, cz, False)
            o = out[s, k * B:min(P, (k + 1) * B)]
            for p in range(o.shape[0]):
                if rot:
                    o[p, 0], o[p, 1], o[p, 2], o[p, 3] = ax[p], bx[p], cx[p], px[p]
                    o[p, 4], o[p, 5], o[p, 6], o[p, 7] = ay[p], by[p], cy[p], py[p]
                    o[p, 8], o[p, 9], o[p, 10], o[p, 11] = az[p], bz[p], cz[p], pz[p]
                    o[p, 12], o[p, 13], o[p, 14], o[p, 15] = 0.0, 0.0, 0.0, 1.0
                else:
                    o[p, 0], o[p, 1], o[p, 2] = px[p], py[p], pz[p]


class LinearisedKernel:
    """First-order model dp ≈ J(q)·δ as one GEMM per group of robots.

    An option, never a silent substitute: `propagate` checks it against the
    exact kernel on a sub-sample and falls back when the figures differ.
    """

    def __init__(self, model):
        self.model = model
        self._q = None

    def evaluate(self, q, deltas, metric: str = "max", want_norms: bool = False, *,
                 effects=None, robot0: int = 0):
        if effects is not None:
            raise ValueError("the linearised kernel covers geometric errors only")
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if self._q is None or self._q.shape != q.shape or not np.array_equal(self._q, q):
            self._q = q.copy()
            self._JT = np.ascontiguousarray(self.model.error_jacobian(q).reshape(-1, self.model.n_params).T)
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        S, P = deltas.shape[0], q.shape[0]
        G = -(-S // GROUP)
        out = ChunkStats(np.empty(S), np.zeros((G, P, 3)), np.zeros((G, P)), np.zeros((G, P)),
                         np.zeros((G, P)), np.empty((S, P)) if (want_norms or metric == "p95") else None)
        for g in range(G):
            r0, r1 = g * GROUP, min(S, (g + 1) * GROUP)
            dp = (deltas[r0:r1] @ self._JT).reshape(r1 - r0, P, 3)   # fixed block shape per group
            sq = dp[..., 0] * dp[..., 0] + dp[..., 1] * dp[..., 1] + dp[..., 2] * dp[..., 2]
            if metric == "max":
                out.metric[r0:r1] = np.sqrt(sq.max(axis=1))
            elif metric == "rms":
                out.metric[r0:r1] = np.sqrt(sq.mean(axis=1))
            if out.norms is not None:
                out.norms[r0:r1] = np.sqrt(sq)
            out.s1[g] = dp.sum(axis=0)
            out.s2[g] = sq.sum(axis=0)
            out.s4[g] = (sq * sq).sum(axis=0)
            out.mx[g] = np.sqrt(sq.max(axis=0))
        if metric == "p95":
            out.metric[:] = np.percentile(out.norms, 95, axis=1)
        if not want_norms:
            out.norms = None
        return out
