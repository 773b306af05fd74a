"""design.yaml → Design: SI values of a full design, and every kind of error
with its field path and line, all reported at once."""
import hashlib
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from tolerance.kinematics import KinematicModel
from tolerance.schema import Design, DesignError, DesignFile, load_design

DATA = Path(__file__).resolve().parents[1] / "data"
FULL = DATA / "full_design.yaml"          # the DESIGN-FILE.md example
DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
ANGLE_MSG = "expected an angle such as '30 arcsec' or '0.01 deg', got '0.05 mm'"

MINIMAL = """\
schema_version: 1
name: two-link arm
robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 100, a: 0, alpha: 90, limits: [-170, 170]}
      - {name: J2, d: 0, a: 300, alpha: 0}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
spec:
  accuracy: 0.5 mm
"""


def write(tmp_path, text, name="design.yaml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def line(text, fragment):
    """1-based line of the first line of `text` containing `fragment`."""
    return next(i for i, s in enumerate(text.splitlines(), 1) if fragment in s)


def errors_of(path):
    with pytest.raises(DesignError) as e:
        load_design(path)
    return e.value


def by_path(err):
    return {p: (ln, msg) for p, ln, msg in err.errors}


def inputs_by_name(design):
    return {inp.name: inp for inp in design.tolerances.inputs}


# ---------------------------------------------------------------- the full example
@pytest.fixture(scope="module")
def full():
    return load_design(FULL)


def test_full_example_loads(full):
    assert isinstance(full, Design) and isinstance(full.raw, DesignFile)
    assert full.name == "PUMA-type arm, shoulder/elbow harmonic drives"
    assert full.sha256 == hashlib.sha256(FULL.read_bytes()).hexdigest()
    assert full.path == FULL
    assert full.model.n_joints == 6 and full.model.joint_names == tuple(f"J{i}" for i in range(1, 7))


def test_full_example_model_matches_the_dh_table_in_si(full):
    d = [0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0]
    a = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]
    alpha = np.array([90, 0, -90, 90, -90, 0]) * DEG
    tool = np.eye(4)
    tool[2, 3] = 0.1
    ref = KinematicModel.from_dh(d, a, alpha, tool=tool)
    q = np.array([[0.1, -0.4, 0.3, 1.0, -0.7, 2.0], [0.0] * 6])
    np.testing.assert_allclose(full.model.tool_pose(q), ref.tool_pose(q), atol=1e-12)
    np.testing.assert_allclose(full.model.limits[1], np.array([-45, 225]) * DEG, rtol=1e-15)


def test_arcsec_tolerance_in_radians(full):
    inp = inputs_by_name(full)["link1.dalpha"]
    assert inp.high == pytest.approx(30 / 3600 * math.pi / 180, rel=1e-15)
    assert inp.low == -inp.high
    assert inp.kind == "angle" and inp.text == "±30 arcsec" and inp.coefficients == {"link1.dalpha": 1.0}


def test_one_sided_tolerance_and_block_distribution(full):
    inputs = inputs_by_name(full)
    dc = inputs["tool.dc"]
    assert (dc.low, dc.high) == (pytest.approx(-1e-4, rel=1e-12), pytest.approx(2e-4, rel=1e-12))
    assert dc.distribution == "uniform" and dc.kind == "length"
    assert inputs["tool.da"].distribution == "uniform"
    # what the tool block does not set keeps the default and its distribution
    assert inputs["tool.dalpha"].distribution == "normal"
    assert inputs["tool.dalpha"].high == pytest.approx(0.01 * DEG, rel=1e-15)


def test_defaults_reach_base_and_tool(full):
    inputs = inputs_by_name(full)
    for name in ("base.da", "base.dalpha", "tool.dgamma", "link5.dc"):
        assert name in inputs
    assert inputs["base.da"].high == pytest.approx(5e-5, rel=1e-12)
    assert inputs["base.da"].k == 3.0
    # 7 transforms × 6 parameters, then the feature
    assert full.tolerances.n_inputs == 43
    params = [inp.name for inp in full.tolerances.inputs if not inp.feature]
    assert params == list(full.model.param_names)


def test_feature_input(full):
    f = full.tolerances.inputs[-1]
    assert f.feature and f.name == "shoulder_bore" and f.kind == "angle"
    assert f.high == pytest.approx(20 * ARCSEC, rel=1e-15)
    assert f.coefficients == {"link1.dalpha": 1.0, "link2.dalpha": -1.0}


def test_other_sections_in_si(full):
    ws = full.workspace
    assert (ws.n_poses, ws.sampling) == (256, "sobol")
    np.testing.assert_allclose(ws.limits[0], [-math.pi / 2, math.pi / 2], rtol=1e-15)
    np.testing.assert_allclose(ws.limits[1:], full.model.limits[1:])
    sp = full.spec
    assert sp.accuracy == pytest.approx(5e-4) and sp.metric == "max"
    assert sp.yield_required == 0.9973 and sp.after_calibration == pytest.approx(1e-4)
    assert sp.regression_margin == pytest.approx(0.05)
    an = full.analysis
    assert (an.samples, an.seed) == (10000, 1)
    assert an.sensitivity.method == "sobol" and an.sensitivity.n == 1024
    assert an.sensitivity.groups == ("transform", "kind") and an.sensitivity.output == "metric"


def test_robot_extras_in_si(full):
    drives = {d.joint: d for d in full.drives}
    hd = drives["J2"]
    assert hd.stiffness_model == "harmonic_drive" and hd.joint_index == 1
    assert hd.params == {"T1": 29.0, "T2": 108.0, "K1": 6.7e4, "K2": 1.1e5, "K3": 1.2e5}
    assert drives["J3"].params == {"k": 5.0e4} and drives["J3"].stiffness_model == "linear"
    assert drives["J1"].stiffness_model is None
    assert drives["J1"].resolution == pytest.approx(2 * math.pi / 250000)
    assert full.base_bearing.moment_stiffness == pytest.approx(2000 / (DEG / 60), rel=1e-12)
    np.testing.assert_array_equal(full.gravity.vector, [0, 0, -9.81])
    masses = {m.name: m for m in full.masses}
    assert masses["link2"].mass == 17.4 and masses["link2"].index == 2
    np.testing.assert_allclose(masses["link2"].com, [-0.3638, 0.006, 0.2275], rtol=1e-12)
    assert full.payload.mass == 2.0 and full.payload.index == 6
    np.testing.assert_allclose(full.payload.com, [0, 0, 0.05])
    assert full.costs["length"].b == pytest.approx(5e-5) and full.costs["angle"].a == 1.0


def test_calibration_in_si(full):
    c = full.calibration
    assert (c.measurements, c.measure, c.robots, c.validation_poses) == (80, "position", 1000, 1000)
    assert c.noise_position == pytest.approx(5e-5)
    assert c.noise_orientation == pytest.approx(0.002 * DEG)
    assert c.instrument_known and not c.identify_compliance
    assert (c.pose_select, c.observability_index, c.candidates) == ("optimised", "O1", 2000)
    # the base 2 m along x of the instrument, turned by 180° about z
    np.testing.assert_allclose(c.T_instrument_base[:3, 3], [2, 0, 0])
    np.testing.assert_allclose(c.T_instrument_base[:3, :3], np.diag([-1, -1, 1]), atol=1e-15)
    np.testing.assert_allclose(c.limits[1], [-45 * DEG, 0.0], rtol=1e-15, atol=1e-15)  # [-120, 0] deg cut to J2's limits


def test_example_in_examples_folder_loads():
    design = load_design(Path(__file__).resolve().parents[2] / "examples" / "puma560.yaml")
    assert design.tolerances.n_inputs > 0


# ---------------------------------------------------------------- tolerance rules
def test_minimal_design_defaults(tmp_path):
    d = load_design(write(tmp_path, MINIMAL))
    assert d.spec.metric == "max" and d.spec.yield_required == 0.9973
    assert d.spec.after_calibration is None and d.spec.regression_margin is None
    assert (d.analysis.samples, d.analysis.seed, d.analysis.sensitivity) == (10000, 0, None)
    assert (d.workspace.n_poses, d.workspace.sampling) == (256, "sobol")
    np.testing.assert_allclose(d.workspace.limits, [[-170 * DEG, 170 * DEG], [-math.pi, math.pi]])
    assert d.calibration is None and d.drives == () and d.masses == () and d.costs == {}
    assert d.tolerances.n_inputs == 18


def test_zero_tolerance_removes_a_parameter(tmp_path):
    text = MINIMAL.replace("tolerances:\n", "tolerances:\n  transforms:\n"
                                           "    link1: {dgamma: 0, da: ±0 mm}\n")
    names = inputs_by_name(load_design(write(tmp_path, text)))
    assert "link1.dgamma" not in names and "link1.da" not in names
    assert "link1.dalpha" in names and len(names) == 16


def test_block_distribution_and_k_apply_to_what_it_sets(tmp_path):
    text = MINIMAL.replace(
        "  default: {length: ±0.05 mm, angle: ±0.01 deg}",
        "  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: uniform, k: 2}\n"
        "  transforms:\n    base: {dc: ±0.2 mm, distribution: normal, k: 4}")
    names = inputs_by_name(load_design(write(tmp_path, text)))
    assert (names["base.dc"].distribution, names["base.dc"].k) == ("normal", 4)
    assert (names["base.da"].distribution, names["base.da"].k) == ("uniform", 2)
    assert names["base.dc"].text == "±0.2 mm"


def test_feature_coefficients_across_kinds(tmp_path):
    text = MINIMAL + """\
  features:
    bore:
      tolerance: ±20 arcsec
      moves: {link1.dalpha: 1.0, link1.dc: 0.3 m/rad, tool.db: 0.1 mm/deg}
      distribution: uniform
    plate:
      tolerance: +0.1/-0.05 mm
      moves: {base.dc: 1, base.dbeta: 2 rad/m}
"""
    text = text.replace("spec:\n  accuracy: 0.5 mm\n", "") + "spec:\n  accuracy: 0.5 mm\n"
    text = text.replace("  default: {length: ±0.05 mm, angle: ±0.01 deg}\n", "")
    d = load_design(write(tmp_path, text))
    bore, plate = d.tolerances.inputs
    assert bore.feature and bore.distribution == "uniform" and bore.kind == "angle"
    assert bore.coefficients["link1.dalpha"] == 1.0
    assert bore.coefficients["link1.dc"] == pytest.approx(0.3)
    assert bore.coefficients["tool.db"] == pytest.approx(1e-4 / DEG)
    assert plate.kind == "length" and (plate.low, plate.high) == (pytest.approx(-5e-5), pytest.approx(1e-4))
    assert plate.coefficients == {"base.dc": 1.0, "base.dbeta": 2.0}


def test_feature_across_kinds_needs_a_unit(tmp_path):
    text = MINIMAL + "  features:\n    bore: {tolerance: ±20 arcsec, moves: {link1.dc: 0.3}}\n"
    text = text.replace("spec:\n  accuracy: 0.5 mm\n", "") + "spec:\n  accuracy: 0.5 mm\n"
    err = errors_of(write(tmp_path, text))
    ((path, ln, msg),) = err.errors
    assert path == "tolerances.features.bore.moves['link1.dc']" and ln == line(text, "bore:")
    assert "needs a unit on its coefficient, such as '0.3 m/rad'" in msg


def test_mdh_and_shape_conventions(tmp_path):
    mdh = MINIMAL.replace("convention: dh", "convention: mdh")
    assert load_design(write(tmp_path, mdh, "mdh.yaml")).model.n_joints == 2
    shape = MINIMAL.replace("""    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 100, a: 0, alpha: 90, limits: [-170, 170]}
      - {name: J2, d: 0, a: 300, alpha: 0}
""", """    convention: shape
    units: {length: mm, angle: deg}
    links: [{c: 100}, {alpha: 90}, {a: 300}]
    joints: [{name: A}, {name: B, type: prismatic, limits: [0, 200]}]
""")
    d = load_design(write(tmp_path, shape, "shape.yaml"))
    assert d.model.joint_names == ("A", "B") and d.model.joint_types[1] == "prismatic"
    np.testing.assert_allclose(d.model.limits[1], [0, 0.2])


def test_prismatic_dh_joint(tmp_path):
    # a prismatic DH joint: d is the variable's zero, offset the constant θ, limits lengths
    text = MINIMAL.replace("{name: J2, d: 0, a: 300, alpha: 0}",
                           "{name: J2, d: 50, a: 300, alpha: 0, type: prismatic, offset: 90,"
                           " limits: [0, 200]}")
    d = load_design(write(tmp_path, text))
    assert d.model.joint_types == ("revolute", "prismatic")
    np.testing.assert_allclose(d.model.limits[1], [0, 0.2])
    ref = KinematicModel.from_dh([0.1, 0.05], [0, 0.3], [math.pi / 2, 0], offset=[0, math.pi / 2],
                                 joint_types=["revolute", "prismatic"])
    q = np.array([[0.3, 0.1]])
    np.testing.assert_allclose(d.model.tool_pose(q), ref.tool_pose(q), atol=1e-12)


def test_urdf_design_with_aliases():
    d = load_design(DATA / "urdf_design.yaml")
    names = inputs_by_name(d)
    # arm7_link2 is the child link of joint 2: the transform link2
    assert names["link2.dalpha"].high == pytest.approx(30 * ARCSEC, rel=1e-15)
    assert d.workspace.limits[0, 1] == pytest.approx(math.pi / 2)


def test_bare_integral_floats_are_counts(tmp_path):
    d = load_design(write(tmp_path, MINIMAL + "analysis: {samples: 1e4}\n"))
    assert d.analysis.samples == 10000 and isinstance(d.analysis.samples, int)


# ---------------------------------------------------------------- errors
def test_error_format_is_one_line_per_error(tmp_path):
    text = MINIMAL.replace("  default: {length: ±0.05 mm, angle: ±0.01 deg}",
                           "  transforms:\n    link1: {dalpha: 0.05 mm}")
    path = write(tmp_path, text)
    err = errors_of(path)
    assert str(err) == f"{path}:{line(text, 'link1:')}: tolerances.transforms.link1.dalpha: {ANGLE_MSG}"
    assert isinstance(err, ValueError)


def test_unknown_key(tmp_path):
    text = MINIMAL.replace("spec:\n  accuracy: 0.5 mm", "spec:\n  accuracy: 0.5 mm\n  metrik: rms")
    (path, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert path == "spec.metrik" and ln == line(text, "metrik")
    assert "unknown key 'metrik'; did you mean 'metric'?" in msg


def test_wrong_unit_in_a_joint(tmp_path):
    text = MINIMAL.replace("a: 300,", "a: 300 kg,")
    (path, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert path == "robot.kinematics.joints[1].a" and ln == line(text, "300 kg")
    assert msg == "expected a length such as '0.05 mm', got '300 kg'"


def test_length_for_an_angle_parameter_and_vice_versa(tmp_path):
    text = MINIMAL + "  transforms:\n    tool: {da: ±0.1 deg, dbeta: ±0.1 mm}\n"
    text = text.replace("spec:\n  accuracy: 0.5 mm\n", "") + "spec:\n  accuracy: 0.5 mm\n"
    errs = by_path(errors_of(write(tmp_path, text)))
    assert errs["tolerances.transforms.tool.da"][1].startswith("expected a length")
    assert errs["tolerances.transforms.tool.dbeta"][1].startswith("expected an angle")


def test_missing_required_field(tmp_path):
    text = MINIMAL.replace("{name: J2, d: 0, a: 300, alpha: 0}", "{name: J2, d: 0, alpha: 0}")
    (path, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert path == "robot.kinematics.joints[1].a" and ln == line(text, "name: J2")
    assert msg == "missing required field"


def test_missing_section(tmp_path):
    text = MINIMAL.replace("spec:\n  accuracy: 0.5 mm\n", "")
    (path, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert (path, ln, msg) == ("spec", 1, "missing required field")


def test_bad_urdf_path(tmp_path):
    text = MINIMAL.replace("""    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 100, a: 0, alpha: 90, limits: [-170, 170]}
      - {name: J2, d: 0, a: 300, alpha: 0}
""", "    convention: urdf\n    file: robots/missing.urdf\n")
    (path, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert path == "robot.kinematics.file" and ln == line(text, "missing.urdf")
    assert msg == f"URDF file not found: {tmp_path / 'robots' / 'missing.urdf'}"


def test_urdf_path_is_relative_to_the_design_file(tmp_path):
    (tmp_path / "robots").mkdir()
    shutil.copy(DATA / "urdf" / "arm7.urdf", tmp_path / "robots" / "arm7.urdf")
    text = (DATA / "urdf_design.yaml").read_text().replace("urdf/arm7.urdf", "robots/arm7.urdf")
    assert load_design(write(tmp_path, text)).model.n_joints == 7


def test_bad_urdf_frame_is_reported_at_its_key(tmp_path):
    shutil.copytree(DATA / "urdf", tmp_path / "urdf")
    text = (DATA / "urdf_design.yaml").read_text().replace("tip: arm7_hand_tcp", "tip: nowhere")
    (path, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert path == "robot.kinematics.tip" and "nowhere" in msg and ln == line(text, "tip: nowhere")


def test_duplicate_key(tmp_path):
    text = MINIMAL.replace("spec:\n  accuracy: 0.5 mm", "spec:\n  accuracy: 0.5 mm\n  accuracy: 1 mm")
    path = write(tmp_path, text)
    (p, ln, msg), = errors_of(path).errors
    assert (p, ln) == ("spec.accuracy", line(text, "accuracy: 1 mm"))
    assert msg == f"duplicate key 'accuracy' (first given on line {line(text, 'accuracy: 0.5')})"


def test_yaml_syntax_error(tmp_path):
    text = MINIMAL.replace("  accuracy: 0.5 mm", "  accuracy: [0.5 mm")
    (p, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert msg.startswith("YAML syntax error") and ln is not None and ln >= line(text, "[0.5 mm")


def test_bad_joint_name_in_limits(tmp_path):
    text = MINIMAL + "workspace:\n  limits: {J3: [-90 deg, 90 deg]}\n"
    (p, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert (p, ln) == ("workspace.limits.J3", line(text, "J3: ["))
    assert msg.startswith("unknown joint 'J3'") and "J1, J2" in msg


def test_bad_transform_name(tmp_path):
    text = MINIMAL + "  transforms:\n    link2: {da: ±1 mm}\n"
    text = text.replace("spec:\n  accuracy: 0.5 mm\n", "") + "spec:\n  accuracy: 0.5 mm\n"
    (p, ln, msg), = errors_of(write(tmp_path, text)).errors
    assert (p, ln) == ("tolerances.transforms.link2", line(text, "link2:"))
    assert "unknown transform 'link2'" in msg and "base, link1, tool" in msg


def test_many_errors_are_reported_at_once(tmp_path):
    text = """\
schema_version: 1
name: many mistakes
robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 100, a: 0, alpha: 90}
      - {name: J2, d: 0, a: 300, alpha: 0}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
  transforms:
    link1: {dalpha: 0.05 mm}
    link5: {da: ±1 mm}
  features:
    bore: {tolerance: ±20 arcsec, moves: {link1.dalpha: 1, link4.dbeta: 1}}
workspace:
  poses: 0
  limits: {J1: [-90 deg, 90 deg], J7: [0 deg, 1 deg]}
spec:
  accuracy: 0.5 mm
  colour: blue
drives:
  J9: {encoder: {counts_per_rev: 2500, reduction: 100}}
"""
    errs = by_path(errors_of(write(tmp_path, text)))
    expected = {
        "tolerances.transforms.link1.dalpha": (line(text, "link1: {dalpha"), ANGLE_MSG),
        "tolerances.transforms.link5": (line(text, "link5:"), "unknown transform 'link5'"),
        "tolerances.features.bore.moves['link4.dbeta']": (line(text, "bore:"), "unknown transform 'link4'"),
        "workspace.poses": (line(text, "poses: 0"), "expected a positive whole number, got 0"),
        "workspace.limits.J7": (line(text, "J7:"), "unknown joint 'J7'"),
        "spec.colour": (line(text, "colour"), "unknown key 'colour'"),
        "drives.J9": (line(text, "J9:"), "unknown joint 'J9'"),
    }
    assert set(errs) == set(expected)
    for path, (ln, msg) in expected.items():
        assert errs[path][0] == ln, path
        assert errs[path][1].startswith(msg), path
    # sorted by line
    lines = [ln for _, ln, _ in errors_of(write(tmp_path, text)).errors]
    assert lines == sorted(lines)


@pytest.mark.parametrize("fragment, replacement, path, message", [
    ("convention: dh", "convention: xyz", "robot.kinematics.convention",
     "expected one of 'dh', 'mdh', 'shape', 'urdf', got 'xyz'"),
    ("schema_version: 1", "schema_version: 2", "schema_version",
     "this tool reads schema_version: 1, got 2"),
    ("accuracy: 0.5 mm", "accuracy: -0.5 mm", "spec.accuracy", "must be positive, got '-0.5 mm'"),
    ("accuracy: 0.5 mm", "accuracy: 0.5 mm\n  yield: 1.5", "spec.yield", "expected a yield in (0, 1]"),
    ("accuracy: 0.5 mm", "accuracy: 0.5 mm\n  metric: mean", "spec.metric",
     "expected 'max', 'rms' or 'p95', got 'mean'"),
    ("units: {length: mm, angle: deg}", "units: {length: mm, angle: mm}",
     "robot.kinematics.units.angle", "expected an angle unit such as 'deg', got 'mm'"),
    ("{name: J2, d: 0, a: 300, alpha: 0}", "{name: J2, d: 0, a: 300, alpha: 0, type: prismatic}",
     "robot.kinematics.joints[1].limits", "a prismatic joint needs limits"),
    ("limits: [-170, 170]", "limits: [170, -170]", "robot.kinematics.joints[0].limits",
     "the lower limit must be below the upper one"),
    ("{name: J2,", "{name: J1,", "robot.kinematics.joints[1].name", "duplicate joint name 'J1'"),
    ("limits: [-170, 170]", "limits: [-170 mm, 170 mm]", "robot.kinematics.joints[0].limits",
     "expected an angle such as '30 arcsec' or '0.01 deg', got '-170 mm'"),
    ("alpha: 0}", "alpha: 0, type: prismatic, offset: 5 mm, limits: [0, 100]}",
     "robot.kinematics.joints[1].offset", "expected an angle such as '30 arcsec' or '0.01 deg', "
     "got '5 mm'"),
    ("alpha: 0}", "alpha: 0, type: linear}", "robot.kinematics.joints[1].type",
     "expected 'revolute', 'continuous' or 'prismatic', got 'linear'"),
])
def test_value_checks(tmp_path, fragment, replacement, path, message):
    text = MINIMAL.replace(fragment, replacement)
    errs = by_path(errors_of(write(tmp_path, text)))
    assert path in errs, errs
    assert errs[path][1].startswith(message), errs[path]


@pytest.mark.parametrize("block, message", [
    ("analysis: {sensitivity: {n: 1000}}", "expected a power of two such as 1024, got 1000"),
    ("analysis: {sensitivity: {n: 1024, converge: {ci: 0.02}}}", "give either n or converge"),
    ("analysis: {sensitivity: {output: pose}}", "output: pose needs pose"),
    ("analysis: {sensitivity: {groups: [kind, kind]}}", "groups must not repeat"),
    ("analysis: {sensitivity: {output: pose, pose: 256}}", "pose 256 is not among the 256"),
    ("calibration: {measure: pose, noise: {position: 0.05 mm}}", "measure: pose needs noise.orientation"),
    ("drives: {J1: {}}", "a drive needs an encoder, a stiffness or both"),
    ("drives: {J1: {stiffness: {model: harmonic_drive, T1: 50 N*m, T2: 10 N*m, K1: 1 N*m/rad, "
     "K2: 1 N*m/rad, K3: 1 N*m/rad}}}", "T1 must be below T2"),
    ("workspace: {limits: {J1: [170 deg, 180 deg]}}", "['170 deg', '180 deg'] does not overlap J1's limits"),
    ("workspace: {sampling: halton}", "expected 'random', 'sobol' or 'grid'"),
    ("base_bearing: {moment_stiffness: 2000 N*m}", "expected a torsional stiffness"),
])
def test_section_checks(tmp_path, block, message):
    text = MINIMAL + block + "\n"
    err = errors_of(write(tmp_path, text))
    assert len(err.errors) == 1, err.errors
    _, ln, msg = err.errors[0]
    assert message in msg and ln == len(text.splitlines())


def test_file_not_found(tmp_path):
    path = tmp_path / "nothing.yaml"
    err = errors_of(path)
    assert err.errors == [("", None, "design file not found")]
    assert str(err) == f"{path}: design file not found"


def test_not_a_mapping(tmp_path):
    err = errors_of(write(tmp_path, "- 1\n- 2\n"))
    assert err.errors[0][1] == 1 and "expected a mapping" in err.errors[0][2]
    assert "empty file" in errors_of(write(tmp_path, "", "empty.yaml")).errors[0][2]


def test_limits_reaching_past_the_joint_limits_are_cut_to_them(tmp_path):
    d = load_design(write(tmp_path, MINIMAL + "workspace: {limits: {J1: [-180 deg, 0 deg]}}\n"))
    i = d.model.joint_names.index("J1")
    assert d.workspace.limits[i, 0] == pytest.approx(d.model.limits[i, 0])
    assert d.workspace.limits[i, 1] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("name,says", [
    ("sid", "unknown measured point 'sid'; did you mean 'side'?"),
    ("tol", "unknown measured point 'tol'; did you mean 'tool'?")])
def test_calibration_tool_names_the_measured_point_or_says_why_not(tmp_path, name, says):
    text = MINIMAL.replace(
        "robot:\n", "robot:\n  tools:\n    side: {xyz: [100, 0, 0], units: {length: mm}}\n") + (
        "calibration:\n  noise: {position: 0.01 mm}\n  tool: " + name + "\n")
    ln, msg = by_path(errors_of(write(tmp_path, text)))["calibration.tool"]
    assert ln == line(text, "  tool: " + name) and says in msg
    for measured in ("tool", "side"):        # robot.tool, or a used tool
        ok = load_design(write(tmp_path, text.replace("  tool: " + name, "  tool: " + measured),
                               "ok.yaml"))
        assert ok.calibration.tool == measured and [t.name for t in ok.tools] == ["side"]
