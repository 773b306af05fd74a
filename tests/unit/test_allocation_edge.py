"""The allocation's edge loop against a known 'simulation' (a closed-form
figure the first-order model gets wrong on purpose), and its verdicts of
infeasibility."""
import numpy as np
import pytest

from tolerance.allocation import BandCost, Constraint, Problem, allocate_at_edge, solve_bands
from tolerance.tolerances import ToleranceInput, ToleranceSet


def _tolerances(K):
    return ToleranceSet(tuple(ToleranceInput(f"x{j}", "length", "normal", -1e-4, 1e-4,
                                             coefficients={f"p{j}": 1.0}) for j in range(K)),
                        tuple(f"p{j}" for j in range(K)))


def _problem(K, true_floor, true_gain, limit, seed=0):
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.5, 2.0, K) * 1e-8
    items = [BandCost(j, f"x{j}", 1e-4, a=1.0, b=rng.uniform(0.5, 2.0) * 1e-4)
             for j in range(K)]
    # the model: F² = 1e-8 + Σ h f²; the "simulation": another floor and gain
    model = Constraint("figure", h, 1e-8, 1.0, limit)

    def simulate(f):
        return {"figure": float(np.sqrt(true_floor + true_gain * np.sum(h * f * f)))}
    return Problem(_tolerances(K), items, [model], simulate), h, items


@pytest.mark.parametrize("true_floor, true_gain", [(2e-8, 0.8), (0.5e-8, 1.3), (1e-8, 1.0)])
def test_the_active_constraint_ends_at_its_edge_under_the_simulation(true_floor, true_gain):
    K, limit = 6, 1.6e-4
    prob, h, items = _problem(K, true_floor, true_gain, limit)
    res = allocate_at_edge(prob)
    assert res["feasible"] and res["at_edge"] and res["verified"]
    f = np.array(res["factors"])
    sim = np.sqrt(true_floor + true_gain * np.sum(h * f * f))
    assert 0.98 * limit <= sim <= limit
    (c,) = res["constraints"]
    assert c["active"] and c["simulated_mm"] == pytest.approx(sim * 1e3)
    # optimal under the corrected model: the closed form of one constraint,
    # f_j ∝ (b_j / h_j)^(1/3) inside the bounds, fills the corrected budget
    B = (c["kappa"] * limit ** 2 - 1e-8)
    assert np.sum(h * f * f) == pytest.approx(B, rel=1e-6)
    free = [j for j in range(K) if res["tolerances"][j]["at_bound"] is None]
    b = np.array([it.b for it in items])
    ratio = f[free] ** 3 * h[free] / b[free]
    assert np.allclose(ratio, ratio[0], rtol=1e-4)
    assert res["exchange_passed"]


def test_a_floor_above_the_limit_is_infeasible_and_said_with_the_simulation():
    prob, _, _ = _problem(4, true_floor=4e-8, true_gain=1.0, limit=1.5e-4)
    res = allocate_at_edge(prob)
    assert not res["feasible"]
    assert "simulated 0.2" in res["note"] and "limit 0.15 mm" in res["note"]


def test_a_pessimistic_model_is_corrected_by_the_tightest_bands():
    # the model's floor (1e-8 m²) alone breaks the limit; the simulated robots
    # have a much lower one, so the tightest bands pass and the solve goes on
    prob, h, _ = _problem(4, true_floor=0.1e-8, true_gain=1.0, limit=0.9e-4)
    res = allocate_at_edge(prob)
    assert res["feasible"] and res["at_edge"]
    assert res["iterations"][0] == {"step": 1, "tightest_bands": True}
    f = np.array(res["factors"])
    assert 0.98 * 0.9e-4 <= np.sqrt(0.1e-8 + np.sum(h * f * f)) <= 0.9e-4
    # a model that is right lands inside the window at the first simulation
    prob, h, _ = _problem(4, true_floor=1e-8, true_gain=1.0, limit=1.6e-4)
    res = allocate_at_edge(prob)
    assert len(res["iterations"]) == 1 and res["constraints"][0]["ratio"] == pytest.approx(0.99)


def test_options_respect_the_bounds_of_their_table():
    it = BandCost(0, "x", 1.0, options=(np.array([0.5, 1.0, 2.0]), np.array([5.0, 2.0, 1.0])),
                  lo=0.5, hi=2.0)
    c = Constraint("c", np.array([1.0]), 0.0, 1.0, limit=1.1)
    f, _, ok = solve_bands([it], [c], 1)
    assert ok and f[0] == 1.0 and it.bound(f[0]) is None
    assert it.bound(2.0) == "widest option" and it.wider(2.0) is None and it.wider(1.0) == 2.0
