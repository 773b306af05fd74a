"""What the design report shows of a forward result, added to its JSON at a
bounded size: the distribution of the robot metric (1,001 quantiles and a
100-bin histogram; every robot's value only when asked), the capability
figures, the nominal tool position at each pose, the nominal frames and the
tolerances as written, and the kind of result."""
from __future__ import annotations

import numpy as np

from .distribution import capability_block, distribution_summary
from .drawing import nominal_frames, tolerances_as_written

KINDS = ("simulated-population", "measured-robot", "fleet", "check")


def add_forward_content(out: dict, result, robots: bool = False) -> dict:
    """Add the report's keys to `out` (AnalysisResult.to_dict's dict)."""
    d, acc = result.design, result.accuracy
    an = acc.analytic
    out.setdefault("kind", "simulated-population")
    out["design"]["nominal"] = nominal_frames(d.model, getattr(d, "tools", ()))
    out["design"]["tolerances"] = tolerances_as_written(d.tolerances)
    mounts = getattr(d, "tool_mounts", None)
    if mounts is not None:                     # the used tools' own mount bands
        out["design"]["tolerances"] += tolerances_as_written(mounts)
    a = out["accuracy"]
    per_robot_mm = np.asarray(acc.metric_per_robot, dtype=float) * 1e3
    a["distribution"] = distribution_summary(per_robot_mm)
    if robots:
        a["robots_mm"] = np.round(per_robot_mm, 6).tolist()
    a["per_pose"]["tool_mm"] = np.round(d.model.tool_position(result.poses) * 1e3, 6).tolist()
    rss = np.linalg.norm(an.mean, axis=-1) + 3.0 * np.sqrt(np.sum(an.rss_sigma ** 2, axis=-1))
    a["capability"] = capability_block(
        acc.metric_per_robot, acc.accuracy_spec, acc.yield_required, a["yield_ci"],
        worst_case_m=float(an.worst_case.max()) if an.worst_case.size else None,
        rss_m=float(rss.max()) if rss.size else None)
    return out
