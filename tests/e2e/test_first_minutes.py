"""A new user's first ten minutes: `init` (PUMA and URDF starters), the
README's calibration example, `tolerance schema` checked by an independent
JSON Schema validator against every shipped design and against bad ones."""
import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.kinematics import KinematicModel
from tolerance.schema import load_design
from tolerance.yamlload import DesignLoader

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_init_starter_has_a_calibration_section(tmp_path):
    r = run("init", tmp_path / "design.yaml")
    assert r.exit_code == 0, r.output
    d = load_design(tmp_path / "design.yaml")
    assert d.calibration is not None and d.spec.after_calibration == pytest.approx(2e-4)
    assert run("init", tmp_path / "design.yaml").exit_code == 2       # exists: no overwrite


def test_init_for_a_urdf_arm(tmp_path):
    (tmp_path / "robots").mkdir()
    urdf = tmp_path / "robots" / "arm6.urdf"
    urdf.write_text((EXAMPLES / "arm6.urdf").read_text())
    target = tmp_path / "designs" / "arm.yaml"
    r = run("init", target, "--urdf", urdf, "--base", "base_link", "--tip", "tool0")
    assert r.exit_code == 0, r.output
    text = target.read_text()
    assert "file: ../robots/arm6.urdf" in text and "link_6, flange, tool0" in text
    d = load_design(target)
    ref = KinematicModel.from_urdf(EXAMPLES / "arm6.urdf", base="base_link", tip="tool0")
    assert np.allclose(d.model.shapes, ref.shapes) and d.model.joint_names == ref.joint_names
    assert d.calibration is not None
    assert run("validate", target).exit_code == 0


def test_init_urdf_with_a_wrong_tip_exit_2_nothing_written(tmp_path):
    r = run("init", tmp_path / "arm.yaml", "--urdf", EXAMPLES / "arm6.urdf", "--tip", "nope")
    assert r.exit_code == 2 and "tip link 'nope' is not a link" in r.output
    assert list(tmp_path.iterdir()) == []


def test_readme_calibration_example_loads(tmp_path):
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## The design file.*?```yaml\n(.*?)```", readme, re.S)[1]
    section = block[block.index("\ncalibration:"):]     # into a whole design (the README's has one joint)
    puma = (EXAMPLES / "puma560.yaml").read_text()
    design = tmp_path / "d.yaml"
    design.write_text(puma[:puma.index("\ncalibration:")] + section)
    d = load_design(design)
    assert d.calibration.measurements == 80 and d.calibration.noise_position == pytest.approx(5e-5)
    assert d.calibration.T_instrument_base[:3, 3] == pytest.approx([2.0, 0, 0])


@pytest.fixture(scope="module")
def schema():
    r = run("schema")
    assert r.exit_code == 0
    s = json.loads(r.output)
    jsonschema.Draft202012Validator.check_schema(s)
    return jsonschema.Draft202012Validator(s)


def _yaml(path_or_text):
    text = path_or_text.read_text() if isinstance(path_or_text, Path) else path_or_text
    return yaml.load(text, Loader=DesignLoader)


DESIGNS = sorted(EXAMPLES.glob("*.yaml")) + sorted((ROOT / "tests" / "data").glob("*.yaml")) \
    + [ROOT / "tolerance" / "starter.yaml"]


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.name)
def test_schema_accepts_every_shipped_design(schema, path):
    errors = [f"{list(e.path)}: {e.message}" for e in schema.iter_errors(_yaml(path))]
    assert errors == []


PUMA = (EXAMPLES / "puma560.yaml").read_text()


@pytest.mark.parametrize("old, new, where", [
    ("  metric: max", "  metric: average", ["spec", "metric"]),
    ("  samples: 10000", "  samplez: 10000", ["analysis"]),
    ("  samples: 10000", "  samples: 1.5", ["analysis", "samples"]),
    ("  accuracy: 1.2 mm", "  accuracy: true", ["spec", "accuracy"]),
    ("link1: {dgamma: ±0.03 deg}", "link1: {dgamma: 1 ± 0.03 deg}",
     ["tolerances", "transforms", "link1", "dgamma"]),
    ("schema_version: 1", "schema_version: 2", ["schema_version"]),
    ("  seed: 1\n", f"  seed: {2 ** 62}\n", ["analysis", "seed"]),
])
def test_schema_rejects_what_the_loader_rejects(schema, tmp_path, old, new, where):
    assert old in PUMA
    text = PUMA.replace(old, new, 1)
    errors = list(schema.iter_errors(_yaml(text)))
    assert errors and any(list(e.absolute_path)[:len(where)] == where
                          or list(e.absolute_path) == where[:-1] for e in errors), \
        [(list(e.absolute_path), e.message) for e in errors]
    (tmp_path / "d.yaml").write_text(text)
    assert run("validate", tmp_path / "d.yaml").exit_code == 2     # the loader agrees
