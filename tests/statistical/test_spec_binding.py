"""Which spec binds (`spec.applies_to`) on a small calibrated UR5-class design
whose uncalibrated robots miss their spec: checked against the forward Monte
Carlo run again with the proposed bands (`propagate`, same robots), and the
exit codes of the command line."""
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tolerance
from tolerance.analysis import design_poses
from tolerance.cli import app
from tolerance.decisions import FORWARD_ROBOTS, calibration_and_decisions
from tolerance.propagate import propagate

ROOT = Path(__file__).resolve().parents[2]


def _source(applies_to=None, accuracy="0.9 mm", promise="0.3 mm", robots=128, max_robots=128):
    """UR5 example: uncalibrated ≈ 1.03 mm at 95 % against 0.9 mm (missed),
    calibrated ≈ 0.11 mm against 0.3 mm."""
    src = (ROOT / "examples/ur5.yaml").read_text()
    spec = f"  yield: 0.95\n"
    if promise:
        spec += f"  after_calibration: {promise}\n"
    if applies_to:
        spec += f"  applies_to: {applies_to}\n"
    src = src.replace("  accuracy: 2.0 mm\n", f"  accuracy: {accuracy}\n")
    src = src.replace("  yield: 0.99\n", spec)
    src += ("\ncalibration:\n  measurements: 40\n  measure: position\n"
            "  noise: {position: 0.05 mm}\n"
            "  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], "
            "units: {length: mm, angle: deg}}\n"
            f"  poses: {{select: random}}\n  validation_poses: 200\n  robots: {robots}\n"
            f"  max_robots: {max_robots}\n")
    return src


def _load(tmp, name, **kw):
    p = Path(tmp) / f"{name}.yaml"
    p.write_text(_source(**kw))
    return tolerance.load_design(p)


def _forward_figure(d, scale):
    """The proposal's uncalibrated figure on the decisions' robots (same seed,
    same count), by the forward Monte Carlo itself."""
    from tolerance.drives import forward_effects
    seed = d.analysis.seed
    poses = design_poses(d, seed)
    r = propagate(d.model, d.tolerances.scaled(scale), poses, samples=FORWARD_ROBOTS, seed=seed,
                  metric=d.spec.metric, accuracy=d.spec.accuracy,
                  effects=forward_effects(d, poses, seed=seed))
    return float(np.quantile(r.metric_per_robot, d.spec.yield_required))


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    d = _load(tmp_path_factory.mktemp("b"), "both")
    return d, calibration_and_decisions(d)[1].to_dict()


def test_both_never_raises_a_missed_uncalibrated_figure(both):
    d, out = both
    recs = out["recommendations"]
    scale = np.array([r["factor"] for r in recs])
    today = _forward_figure(d, np.ones_like(scale))
    assert today > d.spec.accuracy                              # the spec is missed
    assert _forward_figure(d, scale) <= today * (1 + 1e-9)
    # what is loosened moves no tool position: it cannot raise the figure
    for r in recs:
        if r["action"] == "loosen":
            assert r["effect_before_mm"] < 1e-9, r
    kept = [r for r in recs if r["action"] == "keep" and "uncalibrated robots past" in r["reason"]]
    assert kept and all("no proposal makes it worse" in r["reason"] for r in kept)


def test_calibrated_lets_the_uncalibrated_figure_grow(tmp_path, both):
    _, out_both = both
    d = _load(tmp_path, "cal", applies_to="calibrated")
    out = calibration_and_decisions(d)[1].to_dict()
    loose = {r["name"] for r in out["recommendations"] if r["action"] == "loosen"}
    loose_both = {r["name"] for r in out_both["recommendations"] if r["action"] == "loosen"}
    assert loose_both < loose                         # more: the uncalibrated spec sets no limit
    scale = np.array([r["factor"] for r in out["recommendations"]])
    assert _forward_figure(d, scale) > _forward_figure(d, np.ones_like(scale))
    assert out["loosen_check"]["passed"] and out["loosen_check"]["before_binds"] is False


def test_uncalibrated_reduces_to_the_forward_decisions(tmp_path):
    # the forward spec is met here (2 mm): loosen what moves the uncalibrated
    # robots least, judged on them alone
    d = _load(tmp_path, "unc", applies_to="uncalibrated", accuracy="2.0 mm")
    out = calibration_and_decisions(d)[1].to_dict()
    recs = out["recommendations"]
    assert out["after"]["binding"] is False
    loose = [r for r in recs if r["action"] == "loosen"]
    assert loose and all("applies_to: uncalibrated" in r["reason"] for r in recs)
    ms = sum(r["effect_before_mm"] ** 2 for r in recs)
    assert all(r["effect_before_mm"] ** 2 < 0.01 * ms for r in loose)
    scale = np.array([r["factor"] for r in recs])
    fig = _forward_figure(d, scale)
    assert fig <= d.spec.accuracy
    assert out["loosen_check"]["before_loosened_mm"] == pytest.approx(fig * 1e3, rel=1e-12)


def test_calibrated_needs_a_promise_and_sets_the_exit_code(tmp_path):
    runner = CliRunner()
    p = tmp_path / "nopromise.yaml"
    p.write_text(_source(applies_to="calibrated", promise=None))
    r = runner.invoke(app, ["validate", str(p)])
    assert r.exit_code == 2 and "applies_to" in r.output and "nopromise.yaml" in r.output
    # uncalibrated missed (0.9 mm) but not binding; 40 calibrated robots cannot
    # show 95 % … grown to 256 (looks 40, 256) they do
    for cap, code in ((40, 1), (256, 0)):
        p = tmp_path / f"c{cap}.yaml"
        p.write_text(_source(applies_to="calibrated", robots=40, max_robots=cap))
        out = tmp_path / f"c{cap}.json"
        r = runner.invoke(app, ["analyse", str(p), "--samples", 300, "--quiet", "--json", str(out)])
        assert r.exit_code == code, r.output
        import json
        data = json.loads(out.read_text())
        assert data["accuracy"]["binding"] is False and data["accuracy"]["verdict"] != "met"
        after = data["accuracy_after_calibration"]
        assert after["verdict"] == ("met" if code == 0 else "not_shown")
        assert data["inverse"]["settings"]["robots"] == (256 if code == 0 else 40)
