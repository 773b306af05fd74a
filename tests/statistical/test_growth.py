"""The calibrated population grows on its fixed schedule until the
after-calibration verdict is decided: a three-joint arm whose every robot
keeps a loose promise — 200 of them cannot show 99.73 %, the decisive look
(the first block multiple where all robots kept show it at the schedule's
own Bonferroni level, 2,304 of 3 looks) can. Checked
against scipy's Wilson interval and against a population calibrated whole."""
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

import tolerance
from calibration.studies import prepare_calibration
from tolerance.decisions import grow, growth_schedule
from tolerance.propagate import robot_metric

DESIGN = """\
schema_version: 1
name: three-joint arm
robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 300, a: 0,   alpha: 90, limits: [-170, 170]}
      - {name: J2, d: 0,   a: 400, alpha: 0,  limits: [-170, 170]}
      - {name: J3, d: 0,   a: 300, alpha: 0,  limits: [-170, 170]}
  tool: {xyz: [0, 0, 50], units: {length: mm}}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}
workspace:
  poses: 32
spec:
  accuracy: 2 mm
  metric: max
  yield: 0.9973
  after_calibration: PROMISE
analysis:
  samples: 2000
  seed: 3
calibration:
  measurements: 12
  measure: position
  noise: {position: 0.02 mm}
  poses: {select: random}
  validation_poses: 16
  robots: 200
"""


def _design(tmp_path, promise):
    p = Path(tmp_path) / "three.yaml"
    p.write_text(DESIGN.replace("PROMISE", promise))
    return tolerance.load_design(p)


def _wilson_low(k, n, looks):
    return binomtest(k, n).proportion_ci(confidence_level=1 - 0.05 / looks, method="wilson").low


def test_a_yield_of_one_on_200_robots_is_not_shown_then_met_after_growth(tmp_path):
    d = _design(tmp_path, "1 mm")                   # every robot is far inside it
    prep = prepare_calibration(d)
    assert prep.robots == 200
    looks = growth_schedule(200, d.calibration.max_robots, 0.9973)
    L = len(looks)
    assert looks[0] == 200 and looks[-1] == 4096 and L == 3
    # the decisive look, by scipy: all kept shows 99.73 % there, one block earlier it does not
    n1 = looks[1]
    assert n1 % 256 == 0 and _wilson_low(n1, n1, L) >= 0.9973 > _wilson_low(n1 - 256, n1 - 256, L)
    # and more looks would not have helped: at the old doubling schedule's six looks
    # an all-kept population is first shown at 4,096
    assert _wilson_low(2048, 2048, 6) < 0.9973 <= _wilson_low(4096, 4096, 6)
    per = robot_metric(prep.main.error_after, "max")
    assert np.all(per <= 1e-3)
    # before growth: 1.0 on 200 robots does not show 99.73 %, at one look or three
    assert _wilson_low(200, 200, 1) < 0.9973
    grown = grow(d, prep)
    assert [x["verdict"] for x in grown.growth["looks"]] == ["not_shown", "met"]
    assert grown.robots == n1 and grown.looks == 3
    for x in grown.growth["looks"]:                 # the same rule, by scipy
        expect = "met" if _wilson_low(x["robots"], x["robots"], L) >= 0.9973 else "not_shown"
        assert x["verdict"] == expect
    # growth only adds robots: the first 200 are the ones calibrated first
    np.testing.assert_array_equal(grown.main.error_after[:200], prep.main.error_after)
    np.testing.assert_array_equal(grown.main.deltas_true[:200], prep.main.deltas_true)


def test_growth_only_adds_robots_and_stops_when_decided(tmp_path):
    # a promise about half the robots keep: decided (not met) at the first look
    d = _design(tmp_path, "0.06 mm")
    prep = prepare_calibration(d)
    per = robot_metric(prep.main.error_after, "max")
    assert 0.2 < np.mean(per <= 0.06e-3) < 0.9
    grown = grow(d, prep)
    assert grown.robots == 200 and grown.growth["looks"] == [{"robots": 200, "verdict": "not_met"}]
    # robots 200 … 255 added to a population calibrated whole: the same robots
    whole = prep.sim.run(prep.case, 256, prep.validation, q_measured=prep.q)
    more = prep.sim.run(prep.case, 256, prep.validation, q_measured=prep.q, start=200)
    np.testing.assert_allclose(more.error_after, whole.error_after[200:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(more.deltas_true, whole.deltas_true[200:])
