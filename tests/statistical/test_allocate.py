"""`tolerance allocate`: the allocation at its edge, checked by simulations
written here (the calibrated robots through the simulator, the uncalibrated
ones through the forward Monte Carlo on the same robots), and the cost by hand."""
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tolerance
from tolerance.drives import forward_effects
from calibration.studies import Simulator
from tolerance.analysis import design_poses
from tolerance.cli import app
from tolerance.propagate import propagate, robot_metric

ROOT = Path(__file__).resolve().parents[2]
COSTS = "  costs: {length: {a: 1, b: 0.05 mm}, angle: {a: 1, b: 0.01 deg}}\n"


def _design(tmp, costs=COSTS, promise="0.3 mm"):
    src = (ROOT / "examples/ur5.yaml").read_text()
    src = src.replace("  yield: 0.99\n", f"  yield: 0.99\n  after_calibration: {promise}\n")
    src = src.replace("tolerances:\n", "tolerances:\n" + costs)
    src = src.replace("samples: 10000", "samples: 1000")     # the report's forward run
    src += ("\ncalibration:\n  measurements: 40\n  measure: position\n"
            "  noise: {position: 0.05 mm}\n"
            "  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], "
            "units: {length: mm, angle: deg}}\n"
            "  poses: {select: random}\n  validation_poses: 200\n  robots: 60\n")
    path = Path(tmp) / "ur5_costs.yaml"
    path.write_text(src)
    return path


def _uncalibrated(d, scale):
    """The 0.99 quantile of the forward metric of the same 2,000 robots."""
    seed = d.analysis.seed
    poses = design_poses(d, seed)
    r = propagate(d.model, d.tolerances.scaled(scale), poses, samples=2000, seed=seed,
                  metric=d.spec.metric, accuracy=d.spec.accuracy,
                  effects=forward_effects(d, poses, seed=seed))
    return float(np.quantile(r.metric_per_robot, d.spec.yield_required))


def _calibrated(d, scale):
    sim = Simulator(d)
    case = sim.base_case()
    res = sim.run(case, d.calibration.robots, sim.validation_poses(d.calibration.validation_poses),
                  scale=scale, tolerance_cov=d.tolerances.scaled(scale).delta_cov)
    return float(np.quantile(robot_metric(res.error_after, d.spec.metric), d.spec.yield_required))


def _cost(d, f):
    b = {"length": 0.05e-3, "angle": np.radians(0.01)}
    return sum(1 + b[i.kind] / (fk * i.half_width) for i, fk in zip(d.tolerances.inputs, f))


@pytest.fixture(scope="module")
def allocated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("alloc")
    path = _design(tmp)
    out, html = tmp / "a.json", tmp / "a.html"
    r = CliRunner().invoke(app, ["allocate", str(path), "--json", str(out), "--html", str(html),
                                 "--quiet"])
    page = html.read_text()
    assert "Allocation with calibration: constraints" in page
    assert "Allocation without calibration: bands" in page
    return tolerance.load_design(path), r, json.loads(out.read_text())


def test_every_active_constraint_sits_at_its_edge(allocated):
    d, r, data = allocated
    assert r.exit_code == 0, r.output
    for key in ("with_calibration", "without_calibration"):
        res = data["allocation_at_edge"][key]
        assert res["feasible"] and res["at_edge"] and res["verified"]
        f = np.array(res["factors"])
        assert res["cost_allocated"] == pytest.approx(_cost(d, f), rel=1e-12)
        assert res["cost_design"] == pytest.approx(_cost(d, np.ones_like(f)), rel=1e-12)
        assert res["cost_allocated"] < res["cost_design"]
        sims = {"uncalibrated": _uncalibrated, "after_calibration": _calibrated}
        for c in res["constraints"]:
            got = sims[c["name"]](d, f)
            limit = c["limit_mm"] * 1e-3
            assert c["verdict"] in ("met", "not_met", "not_shown")
            assert got <= limit * (1 + 1e-9), (key, c)
            if c["active"]:
                assert got >= 0.98 * limit, (key, c)
        assert any(c["active"] for c in res["constraints"])
        for t, fk in zip(res["tolerances"], f):
            held = t["at_bound"]
            assert held in (None, "upper", "lower")
            assert (held == "upper") == (fk >= 4.0 * (1 - 1e-9))
            assert (held == "lower") == (fk <= 0.25 * (1 + 1e-9))


def test_an_exchange_does_not_lower_the_cost(allocated):
    """Widen the band with the largest cost share ×1.2, tighten all the others
    by one factor until the simulated uncalibrated figure is back at its
    limit: the cost by hand must not be lower."""
    d, _, data = allocated
    res = data["allocation_at_edge"]["without_calibration"]
    assert res["exchange_passed"] and res["exchange"]
    f = np.array(res["factors"])
    limit = res["constraints"][0]["limit_mm"] * 1e-3
    free = [k for k, t in enumerate(res["tolerances"]) if t["at_bound"] is None]
    j = max(free, key=lambda k: res["tolerances"][k]["cost_allocated"])
    lo, hi = 0.8, 1.0
    for _ in range(8):
        s = 0.5 * (lo + hi)
        g = f * s
        g[j] = f[j] * 1.2
        lo, hi = (s, hi) if _uncalibrated(d, np.clip(g, 0.25, 4.0)) <= limit else (lo, s)
    g = np.clip(f * lo, 0.25, 4.0)
    g[j] = f[j] * 1.2
    assert _uncalibrated(d, g) <= limit
    assert _cost(d, g) >= res["cost_allocated"]


def test_options_and_per_input_costs(tmp_path):
    costs = ("  costs:\n    length: {a: 1, b: 0.05 mm}\n    angle: {a: 1, b: 0.01 deg}\n"
             "    inputs:\n      base.da: {a: 2, b: 0.2 mm}\n"
             "      base.dgamma: {options: [{tolerance: ±0.02 deg, cost: 9}, "
             "{tolerance: ±0.05 deg, cost: 3}, {tolerance: ±0.2 deg, cost: 1}]}\n")
    d = tolerance.load_design(_design(tmp_path, costs))
    from tolerance.allocation import band_costs
    items = {it.name: it for it in band_costs(d.tolerances, d.costs)}
    assert len(items) == d.tolerances.n_inputs
    assert items["base.da"].cost(1.0) == pytest.approx(2 + 0.2 / 0.3)
    assert items["link1.da"].cost(1.0) == pytest.approx(1 + 0.05 / 0.1)
    opt = items["base.dgamma"]                    # the design's band is ±0.05 deg
    assert opt.cost(1.0) == 3 and opt.cost(0.4) == 9 and opt.cost(4.0) == 1
    assert (opt.tightest, opt.widest) == (pytest.approx(0.4), pytest.approx(4.0))


@pytest.mark.parametrize("seed", range(4))
def test_discrete_options_solve_to_everett_optimality(seed):
    """With options only, the Lagrangian's choice is the cheapest of all
    combinations that use no more of the budget (Everett 1963): checked by
    enumerating every combination."""
    import itertools

    from tolerance.allocation import BandCost, Constraint, solve_bands
    rng = np.random.default_rng(seed)
    K = 5
    items = []
    for j in range(K):
        fs = np.sort(rng.uniform(0.3, 3.0, 3))
        cs = np.sort(rng.uniform(1.0, 10.0, 3))[::-1]        # wider is cheaper
        items.append(BandCost(j, f"x{j}", 1.0, options=(fs, cs), lo=fs[0], hi=fs[-1]))
    h = rng.uniform(0.2, 1.0, K)
    tight = sum(hj * it.options[0][0] ** 2 for hj, it in zip(h, items))
    wide = sum(hj * it.options[0][-1] ** 2 for hj, it in zip(h, items))
    B = 0.5 * (tight + wide)                      # between the tightest and the widest
    c = Constraint("c", h, 0.0, 1.0, limit=np.sqrt(B))
    f, _, ok = solve_bands(items, [c], K)
    assert ok and h @ (f * f) <= B * (1 + 1e-12)
    use, cost = h @ (f * f), sum(it.cost(f[it.index]) for it in items)
    for combo in itertools.product(range(3), repeat=K):
        g = np.array([it.options[0][k] for it, k in zip(items, combo)])
        if h @ (g * g) <= use * (1 + 1e-12):
            assert sum(it.options[1][k] for it, k in zip(items, combo)) >= cost - 1e-9


def test_bad_costs_name_the_field_and_exit_2(tmp_path):
    costs = ("  costs:\n    inputs:\n      base.dq: {a: 1, b: 0.1 mm}\n"
             "      base.da: {a: 1, b: 0.1 mm, options: [{tolerance: ±0.1 mm, cost: 1}]}\n")
    path = _design(tmp_path, costs)
    r = CliRunner().invoke(app, ["allocate", str(path)])
    assert r.exit_code == 2
    assert f"{path}:23: tolerances.costs.inputs['base.dq']: unknown tolerance input" in r.output
    assert f"{path}:24: tolerances.costs.inputs['base.da']: give either b" in r.output
    plain = _design(tmp_path, costs="")
    r = CliRunner().invoke(app, ["allocate", str(plain)])
    assert r.exit_code == 2 and "tolerances.costs" in r.output
