"""Sobol sensitivity of the accuracy after calibration: which tolerances
still matter once the robots are calibrated.

Each row of the Saltelli design is a robot whose error at the validation
poses after calibration is

    e(x, r) = T·δ(x) + N_r

T the first-order transfer of the identification (`calibration.transfer`:
what calibration leaves of each error), δ(x) the errors of the row's
tolerance inputs x, and N_r what robot r of the design's calibrated
population has besides its tolerances — instrument noise, drive deflection
with its own masses, encoder quantisation, bearing tilt, non-linearity —
taken from the simulation (its error vector minus T·δ_r). The robot index r
is one extra input (uniform over the R robots), so noise, masses and encoder
draws are swapped as one group and do not inflate every ST. The output is
the design's robot metric (or its sensitivity output) over the validation
poses; groupings as in the forward mode (`tolerance.sensitivity`), with the
extra input a group of its own. Indices, intervals and convergence are
`sensitivity.sobol_for_function`'s (SALib).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Optional

import numpy as np

from .propagate import robot_metric
from .sensitivity import (
    COORDINATES,
    Convergence,
    _groupings,
    group_labels,
    sobol_for_function,
)
from .tolerances import ToleranceInput, ToleranceSet

NON_TOLERANCE = "non-tolerance (noise, drives, encoders)"
DEFAULT_N = 1024
MAX_N = 4096             # the convergence mode doubles N up to here


def robot_parts(design, prepared, transfer, *, tool=None, study=None):
    """(T (V, 3, n_params), N (R, V, 3), E (R, V, 3), M (V, 3, n_mount) or None):
    the transfer at the measured point (tool None) or at used tool `tool`,
    each robot's non-tolerance part of its simulated after-calibration error
    there, that error [m] (robots 0 … R−1, R the design's
    `calibration.robots`), and the transfer of the mounts that reach that
    point (`mount_tools`: the tool's own, all of it unless its point is
    taught, and the measured tool's, whose mount the estimate carries)."""
    from .factors import FactorStudy
    st = study or FactorStudy(design, prepared, transfer)
    pt = st.points[tool]
    names = mount_tools(design, tool)
    if tool is None:
        T, M = transfer.after, None
    else:
        T, M = st.transfer_at(tool)
    M = _mount_transfer(design, st, T, M, tool, names)
    N = pt.sim - np.einsum("vip,rp->rvi", T, st.deltas)
    if M is not None:
        N = N - np.einsum("vij,rj->rvi", M, _mounts_of(design, prepared, names, st.R))
    return T, N, pt.sim, M


def mount_tools(design, tool) -> tuple:
    """The used tools whose own mount errors reach the point `tool` (None:
    the measured point) after calibration, in the design's order: the tool
    itself, and the tool the robot is measured at (its mount is identified
    into the chain's tool transform, so the estimate carries it to every
    other point)."""
    from .tools import measured_tool
    u = measured_tool(design)
    want = {tool} | ({u.name} if u is not None else set())
    return tuple(t.name for t in getattr(design, "tools", ()) or () if t.name in want)


def _mount_transfer(design, st, T, M_own, tool, names):
    """(V, 3, 6·len(names)) or None: what calibration leaves at point `tool`
    per unit mount error of each tool in `names`. The measured tool u's
    δ_u enters the measured chain's last six (δ'_n = Ad·δ_n + δ_u to first
    order), so at a point where it is not carried its column is the
    estimate's (T per unit δ' less the truth's own J·S), where it is (u
    itself, the measured point) T per unit δ' on the last six."""
    if not names:
        return None
    u = st.u
    V = T.shape[0]
    out = np.zeros((V, 3, 6 * len(names)))
    for k, name in enumerate(names):
        cols = slice(6 * k, 6 * k + 6)
        if name == tool:
            out[..., cols] = M_own
        elif u is not None and name == u.name:
            Tu = (T @ st.Mi)[..., -6:]                     # per unit δ'_n, taught if tool is
            if tool is None:
                out[..., cols] = Tu
            else:
                pt = st.points[tool]
                carried = pt.P_geo[..., -6:]               # the truth's part: not this tool's
                out[..., cols] = Tu - np.moveaxis(pt.teach(np.moveaxis(carried, -1, 0)), 0, -1)
    return out


def _mounts_of(design, prepared, names, R):
    """(R, 6·len(names)) the mount errors of those tools of robots 0 … R−1."""
    from .tools import mount_deltas, mount_of
    m = mount_deltas(design.tool_mounts, seed=prepared.sim.seed, start=0, stop=R)
    by = {t.name: t for t in design.tools}
    return np.concatenate([mount_of(m, by[n]) for n in names], axis=1)


def tool_mount_set(design, tool) -> ToleranceSet:
    """Mount inputs of used tool `tool` (a name, or a sequence of names) as a
    ToleranceSet over their six parameters each (tools.<u>.dalpha … dc), in
    the order given."""
    names = (tool,) if isinstance(tool, str) else tuple(tool)
    ms = design.tool_mounts
    params, inputs = [], []
    for name in names:
        prefix = f"tools.{name}."
        params += [p for p in ms.param_names if p.startswith(prefix)]
        inputs += [i for i in ms.inputs if i.name.startswith(prefix)]
    return ToleranceSet(tuple(inputs), tuple(params))


def mount_labels(mounts: ToleranceSet, grouping) -> list:
    """Group label of each mount input: the mount of tool u is one transform
    `tools.u`; by kind its kind; by feature a parameter (and in a grouping
    given by labels, `tools.u` too)."""
    out = []
    for inp in mounts.inputs:
        tool = "tools." + inp.name.split(".")[1]
        if grouping == "kind":
            out.append(inp.kind)
        elif grouping == "feature":
            out.append("parameters")
        else:
            out.append(tool)
    return out


def after_function(design, T, N, *, output="metric", pose=None, coordinate=None,
                   M=None, mounts: Optional[ToleranceSet] = None):
    """callable(x (rows, D [+ D_m] + 1)) → output per row, and its
    description; with M and mounts, the D_m inputs after the design's are
    the tool's mount inputs."""
    V = N.shape[1]
    if output in ("coordinate", "norm"):
        if pose is None or not 0 <= int(pose) < V:
            raise ValueError(f"pose must be a validation pose index in 0 … {V - 1}, got {pose!r}")
        pose = int(pose)
    if output == "coordinate" and coordinate not in COORDINATES:
        raise ValueError(f"coordinate must be one of {COORDINATES}, got {coordinate!r}")
    how = dict(output=output, pose=pose, coordinate=coordinate, metric=design.spec.metric)
    func = functools.partial(_after_values, parts=(design.tolerances, T, N, M, mounts), **how)
    what = {"metric": f"{design.spec.metric} position error over the {V} validation poses",
            "rms": f"RMS position error over the {V} validation poses",
            "mean_square": f"mean square position error over the {V} validation poses",
            "coordinate": f"{coordinate} error at validation pose {pose}",
            "norm": f"position error at validation pose {pose}"}[output]
    return func, f"after calibration: {what} [m]"


def _after_values(x, *, parts, output, pose, coordinate, metric):
    """`after_function`'s output of rows x; parts (tolerances, T, N, M, mounts)."""
    tol, T, N, M, mounts = parts
    R, V = N.shape[0], N.shape[1]
    D = tol.n_inputs
    Dm = 0 if mounts is None else mounts.n_inputs
    r = np.minimum((x[:, D + Dm] * R).astype(int), R - 1)
    delta = tol.to_deltas(x[:, :D])
    mount = mounts.to_deltas(x[:, D:D + Dm]) if Dm else None
    if output == "coordinate":
        i = COORDINATES.index(coordinate)
        out = delta @ T[pose, i] + N[r, pose, i]
        return out + mount @ M[pose, i] if Dm else out
    if output == "norm":
        e = delta @ T[pose].T + N[r, pose]
        return np.linalg.norm(e + mount @ M[pose].T if Dm else e, axis=-1)
    e = (delta @ T.reshape(V * 3, -1).T).reshape(-1, V, 3) + N[r]
    if Dm:
        e = e + (mount @ M.reshape(V * 3, -1).T).reshape(-1, V, 3)
    norms = np.linalg.norm(e, axis=-1)
    if output == "mean_square":
        return np.mean(norms ** 2, axis=1)
    return robot_metric(norms, "rms" if output == "rms" else metric)


PIECES_PER_TASK = 8      # the evaluator's pieces of rows in one task on a cluster
PIECES_PER_CALL = 1024   # and in one call of the cluster's function (a Saltelli batch or so)


class _OnCluster:
    """`after_function`'s func with its rows evaluated on a Dask cluster:
    the parts (the robots' N is R·V·3 numbers) scattered to every worker once,
    like the forward Monte Carlo's model; a call cut into the local
    evaluator's pieces of `piece` rows, PIECES_PER_TASK to a task, so each
    row's output is the one a local run computes, bit for bit."""

    def __init__(self, client, func, piece):
        self.client, self.piece = client, int(piece)
        self.how = {k: v for k, v in func.keywords.items() if k != "parts"}
        # keys of their own (hash=False): equal data scattered by another call
        # (the same tolerances, a None) would share a key, and that call's
        # release could take the data from under this one's tasks
        self.parts = client.scatter(list(func.keywords["parts"]), broadcast=True, hash=False)

    def __call__(self, x):
        step = self.piece * PIECES_PER_TASK
        futures = [self.client.submit(_pieces_on_worker, x[a:a + step], self.piece,
                                      self.parts, self.how, pure=False)
                   for a in range(0, x.shape[0], step)]
        return np.concatenate([f.result() for f in futures]) if futures else np.zeros(0)


def _pieces_on_worker(x, piece, parts, how):
    return np.concatenate([_after_values(x[a:a + piece], parts=tuple(parts), **how)
                           for a in range(0, x.shape[0], piece)])


def _settings(design, n, converge):
    """(output, pose, coordinate, n, converge, groupings) from analysis.sensitivity."""
    st = design.analysis.sensitivity
    output, pose, coordinate = "metric", None, None
    if st is not None and st.output == "rms":
        output = "rms"
    elif st is not None and st.output == "pose":
        pose = st.pose
        output, coordinate = ("norm", None) if st.coordinate == "norm" else \
            ("coordinate", st.coordinate)
    if converge is None and n is None and st is not None and st.converge is not None:
        c = st.converge
        converge = Convergence(threshold=c.ci, max_n=min(c.max_n, MAX_N), top=c.top)
    n = n or (st.n if st is not None and st.n else DEFAULT_N)
    groupings = tuple(st.groups) if st is not None else ()
    return output, pose, coordinate, n, converge, groupings


def after_calibration_sensitivity(design, prepared, transfer, *, n: Optional[int] = None,
                                  converge=None, seed: Optional[int] = None,
                                  output: Optional[str] = None, pose=None, coordinate=None,
                                  groupings=None, progress=None, tool: Optional[str] = None,
                                  study=None, client=None):
    """Sobol S1/ST of the after-calibration output (module docstring): a
    `SensitivityResult` over the design's inputs, the mount inputs that
    reach the point (`mount_tools`: with `tool`, a used tool, its own; when
    the robot is measured at a used tool, that tool's, at every point) and
    the non-tolerance input; its linear_share is each input's first-order share of the
    after-calibration mean square (the non-tolerance input: the rest).
    client: a `dask.distributed.Client` the Saltelli rows are evaluated on
    (the same numbers as here)."""
    out0, pose0, coord0, n, converge, groups0 = _settings(design, n, converge)
    output = output or out0
    pose = pose0 if pose is None else pose
    coordinate = coord0 if coordinate is None else coordinate
    groupings = groups0 if groupings is None else tuple(groupings)
    tol = design.tolerances
    T, N, E, M = robot_parts(design, prepared, transfer, tool=tool, study=study)
    names = mount_tools(design, tool)
    mounts = tool_mount_set(design, names) if names else None
    func, desc = after_function(design, T, N, output=output, pose=pose, coordinate=coordinate,
                                M=M, mounts=mounts)
    if tool is not None:
        desc = desc.replace("after calibration:", f"after calibration, at tool {tool}:")
    extra = ToleranceInput(NON_TOLERANCE, "length", "uniform", 0.0, 1.0,
                           text=f"one of the {N.shape[0]} calibrated robots")
    own = tuple(tol.inputs) + (tuple(mounts.inputs) if mounts is not None else ())
    params = tuple(tol.param_names) + (tuple(mounts.param_names) if mounts is not None else ())
    ts = ToleranceSet(own + (extra,), params)
    tail = lambda g: (mount_labels(mounts, g) if mounts is not None else []) + [NON_TOLERANCE]
    pairs = [(g, list(group_labels(tol, g)) + tail(g)) if isinstance(g, str) else
             (g[0], list(g[1]) + tail(None)) for g in groupings]
    _groupings(pairs, ts)
    seed = design.analysis.seed if seed is None else int(seed)
    chunk = max(1, (1 << 18) // max(N.shape[1], 1))
    if client is not None:
        func, chunk = _OnCluster(client, func, chunk), chunk * PIECES_PER_CALL
    res = sobol_for_function(func, ts, n=n, seed=seed, groupings=pairs, converge=converge,
                             chunk=chunk, description=desc, progress=progress)
    m2 = tol.input_mean ** 2 + tol.input_sigma ** 2
    if tool is None:
        C = tol.coefficient_matrix
        ms = transfer.mean_square(C, m2, after=True) if tol.n_inputs else np.zeros(0)
    else:
        e = np.einsum("vip,kp->kvi", T, tol.coefficient_matrix)
        ms = m2 * np.mean(np.sum(e * e, axis=2), axis=1)
    if mounts is not None and mounts.n_inputs:
        em = np.einsum("vij,kj->kvi", M, mounts.coefficient_matrix)
        ms = np.r_[ms, (mounts.input_mean ** 2 + mounts.input_sigma ** 2)
                   * np.mean(np.sum(em * em, axis=2), axis=1)]
    total = float(np.mean(np.sum(E ** 2, axis=-1)))
    share = np.append(ms, max(total - ms.sum(), 0.0)) / max(total, 1e-300)
    return dataclasses.replace(res, linear_share=share,
                               methods={**res.methods, "linear_share":
                                        "first-order share of the after-calibration mean "
                                        "square (calibration.transfer); the non-tolerance "
                                        "input: the rest of the simulated robots' mean square"})


def design_transfer(design, prepared):
    """`calibration.transfer` of the design's calibration case (as the inverse mode builds it)."""
    from calibration.tools import measured_transfer
    sim, case, q, val = prepared.sim, prepared.case, prepared.q, prepared.validation
    kw = sim.compliance_arguments(case, q)
    if kw:
        kw["compliance_torques_validation"] = sim._torques(val)
    return measured_transfer(
        design, q, val, measure=case.measure, noise_position=case.noise_position,
        noise_orientation=case.noise_orientation if case.measure == "pose" else None,
        tolerance_cov=design.tolerances.delta_cov, **kw)


def _details(design, res, tool=None):
    from .describe import short_description
    details = res.to_dict()
    details.pop("inputs")
    inputs = list(design.tolerances.inputs)
    names = mount_tools(design, tool)
    if names:
        inputs += list(tool_mount_set(design, names).inputs)
    details["short_descriptions"] = {inp.name: short_description(inp) for inp in inputs}
    details["short_descriptions"][NON_TOLERANCE] = (
        "one of the calibrated robots: its noise, masses, encoders")
    details["linear_share_is"] = ("first-order share of the after-calibration mean square "
                                  "(the non-tolerance input: the rest), not a Sobol index")
    return details


def sensitivity_after_calibration_json(design, prepared, *, n: Optional[int] = None,
                                       progress=None, client=None) -> dict:
    """{'sensitivity_after_calibration': records (the forward entries' keys),
    'sensitivity_after_calibration_details': how they were made}; with used
    tools also 'sensitivity_after_calibration_per_tool': {tool: records}
    (its mount inputs among them) and the details' `per_tool`. client: the
    Dask client the rows are evaluated on; by default the one the prepared
    robots ran on (`prepared.sim.client`), none for a local run."""
    from .factors import FactorStudy
    client = prepared.sim.client if client is None else client
    transfer = design_transfer(design, prepared)
    study = FactorStudy(design, prepared, transfer)
    res = after_calibration_sensitivity(design, prepared, transfer, n=n, progress=progress,
                                        study=study, client=client)
    out = {"sensitivity_after_calibration": res.to_records(),
           "sensitivity_after_calibration_details": _details(design, res)}
    tools = [t.name for t in getattr(design, "tools", ())]
    if tools:
        per, det = {}, {}
        for u in tools:
            r = after_calibration_sensitivity(design, prepared, transfer, n=n,
                                              progress=progress, tool=u, study=study,
                                              client=client)
            per[u], det[u] = r.to_records(), _details(design, r, u)
        out["sensitivity_after_calibration_per_tool"] = per
        out["sensitivity_after_calibration_details"]["per_tool"] = det
    return out
