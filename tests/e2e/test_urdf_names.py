"""A URDF's own link names name transforms, and `tolerance validate` shows
which: the table's offsets against the URDF's joint origins read here."""
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.cli.basic import _rpy, transform_rows
from tolerance.schema import DesignError, load_design
from tolerance.transforms import pose_from_xyz_rpy

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
runner = CliRunner()
DESIGN = (EXAMPLES / "arm6_urdf.yaml").read_text()


def _design(tmp_path, transforms):
    text = DESIGN.replace("  transforms:\n    base: {da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm}\n"
                          "    tool: {da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm, dalpha: ±0.03 deg, "
                          "dbeta: ±0.03 deg}\n", f"  transforms: {transforms}\n")
    assert "transforms: {" in text
    (tmp_path / "arm6.urdf").write_text((EXAMPLES / "arm6.urdf").read_text())
    (tmp_path / "d.yaml").write_text(text)
    return tmp_path / "d.yaml"


def _bands(d):
    return {i.name: (i.low, i.high) for i in d.tolerances.inputs}


@pytest.mark.parametrize("alias, canonical", [("tool0", "tool"), ("flange", "tool"),
                                              ("link_6", "tool"), ("link_3", "link3"),
                                              ("base_link", "base")])
def test_urdf_link_names_are_aliases(tmp_path, alias, canonical):
    by_alias = load_design(_design(tmp_path, f"{{{alias}: {{da: ±0.4 mm}}}}"))
    by_name = load_design(_design(tmp_path, f"{{{canonical}: {{da: ±0.4 mm}}}}"))
    assert _bands(by_alias) == _bands(by_name)
    assert _bands(by_alias)[f"{canonical}.da"] == pytest.approx((-4e-4, 4e-4))


def test_two_names_of_one_transform_refused(tmp_path):
    with pytest.raises(DesignError, match=r"'tool0' names the same transform as 'flange'"):
        load_design(_design(tmp_path, "{flange: {da: ±0.1 mm}, tool0: {db: ±0.1 mm}}"))


def test_validate_table_against_the_urdf():
    r = runner.invoke(app, ["validate", str(EXAMPLES / "arm6_urdf.yaml")])
    assert r.exit_code == 0, r.output
    for word in ("transform", "joint_1", "base_link", "tool0", "aliases"):
        assert word in r.output
    rows = {row[0]: row for row in transform_rows(load_design(EXAMPLES / "arm6_urdf.yaml").model)}
    assert list(rows) == ["base", "link1", "link2", "link3", "link4", "link5", "tool"]
    root = ET.parse(EXAMPLES / "arm6.urdf").getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for k, name in enumerate(["base", "link1", "link2", "link3", "link4", "link5"]):
        jn = f"joint_{k + 1}"
        _, frames, joint, offset, also = rows[name]
        el = joints[jn]
        assert joint == jn
        assert frames == f"{el.find('parent').get('link')} → {el.find('child').get('link')}"
        assert also == el.find("parent").get("link")
        xyz = [float(v) for v in el.find("origin").get("xyz").split()]
        assert [float(v) for v in offset.split(" / ")[0].split(",")] == \
            pytest.approx(np.multiply(xyz, 1e3))
    assert rows["tool"][4] == "link_6, flange, tool0" and rows["tool"][1] == "link_6 → tool point"


def test_rpy_round_trip():
    rng = np.random.default_rng(5)
    for rpy in rng.uniform([-3, -1.5, -3], [3, 1.5, 3], (50, 3)):
        back = _rpy(pose_from_xyz_rpy([0, 0, 0], rpy)[:3, :3])
        assert np.allclose(pose_from_xyz_rpy([0, 0, 0], back), pose_from_xyz_rpy([0, 0, 0], rpy))
