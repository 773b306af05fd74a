"""A catalogue of bad inputs through the CLI: design YAML, URDF, baseline
JSON, command-line values and output paths. Each case asserts exit code 2,
the message's location (file, field path, line where the file has lines)
and that nothing was written, neither the outputs nor a temporary file."""
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest
from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
PUMA = (EXAMPLES / "puma560.yaml").read_text()
runner = CliRunner()


def line_of(text, needle):
    return next(i for i, l in enumerate(text.splitlines(), 1) if needle in l)


def sub(old, new, text=PUMA):
    assert old in text, old
    return text.replace(old, new, 1)


URDF_HEAD = '<?xml version="1.0"?>\n<robot name="two">\n'
LINKS = "".join(f'  <link name="{n}"/>\n' for n in ("base", "l1", "l2", "tool0"))


def joint(name, parent, child, jtype="revolute", origin='xyz="0 0 0.3" rpy="0 0 0"',
          limit='lower="-2" upper="2"'):
    lim = "" if limit is None else f'<limit {limit} effort="1" velocity="1"/>'
    return (f'  <joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin {origin}/><axis xyz="0 0 1"/>{lim}</joint>\n')


def urdf(*joints, links=LINKS):
    return URDF_HEAD + links + "".join(joints) + "</robot>\n"


GOOD_JOINTS = (joint("j1", "base", "l1"), joint("j2", "l1", "l2"),
               joint("j2-tool0", "l2", "tool0", "fixed", limit=None))
URDF_DESIGN = """schema_version: 1
name: two-joint URDF arm
robot:
  kinematics: {convention: urdf, file: arm.urdf, base: base, tip: tool0}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
spec: {accuracy: 1 mm}
analysis: {samples: 200}
"""


@dataclass
class Case:
    """files: name → text or bytes in tmp_path (d.yaml is the design);
    args: the command line ({tmp} is tmp_path); where: regexes the output
    must match."""
    id: str
    args: list
    where: list
    files: dict = field(default_factory=dict)
    setup: Callable = None


def design_case(id, text, where, extra=None, setup=None):
    files = {"d.yaml": text, **(extra or {})}
    return Case(id, ["analyse", "{tmp}/d.yaml", "--json", "{tmp}/out.json", "--html",
                     "{tmp}/out.html", "--quiet"], where, files, setup)


def _deep_block(n):
    return "schema_version: 1\nname: deep\nrobot:\n" + "".join(
        "  " * (i + 1) + f"k{i}:\n" for i in range(n)) + "  " * (n + 1) + "x: 1\n"


CASES = [
    # ---- design YAML
    design_case("yaml-nested-1000-block", _deep_block(1000),
                [r"d\.yaml:\d+: YAML syntax error: nested deeper than 64 levels"]),
    design_case("yaml-nested-1000-flow", "schema_version: 1\nname: x\nrobot: " + "[" * 1000
                + "]" * 1000 + "\n", [r"d\.yaml:3: YAML syntax error: nested deeper"]),
    design_case("yaml-nul-byte", sub("name: PUMA", "name: PU\0MA"),
                [rf"d\.yaml:{line_of(PUMA, 'name: PUMA')}: a NUL byte .*column 9"]),
    design_case("yaml-control-character", sub("name: PUMA", "name: PU\x07MA"),
                [rf"d\.yaml:{line_of(PUMA, 'name: PUMA')}: the character U\+0007"]),
    design_case("yaml-not-utf8", PUMA.encode("utf-8").replace(b"PUMA", b"PUMA\xff", 1),
                [r"d\.yaml: not UTF-8 text \(byte \d+\)"]),
    design_case("yaml-over-1-MiB", PUMA + "#" * 80 + "\n" * 0 + ("# padding\n" * 110_000),
                [r"d\.yaml: larger than the 1 MiB limit of a design file"]),
    design_case("yaml-50-MB", None, [r"d\.yaml: larger than the 1 MiB limit of a design file "
                                     r"\(52,428,800 bytes\)"],
                setup=lambda tmp: _sparse(tmp / "d.yaml", 50 * 2 ** 20)),
    design_case("yaml-dev-zero", None, [r"/dev/zero: larger than the 1 MiB limit"]),
    design_case("yaml-empty", "", [r"d\.yaml:1: expected a mapping"]),
    design_case("yaml-a-list", "- 1\n- 2\n", [r"d\.yaml:1: expected a mapping .* got a list"]),
    design_case("yaml-folder", None, [r"d\.yaml: is a directory"],
                setup=lambda tmp: (tmp / "d.yaml").mkdir()),
    design_case("yaml-python-tag", sub("name: PUMA", "name: !!python/object:os.system PUMA"),
                [rf"d\.yaml:{line_of(PUMA, 'name: PUMA')}: YAML syntax error"]),
    design_case("yaml-duplicate-key", sub("  seed: ", "  seed: 5\n  seed: "),
                [rf"d\.yaml:{line_of(PUMA, '  seed: ') + 1}: analysis\.seed: duplicate key"]),
    design_case("seed-2^62-in-file", sub(re.search(r"  seed: \d+", PUMA)[0],
                                         f"  seed: {2 ** 62}"),
                [rf"d\.yaml:{line_of(PUMA, '  seed: ')}: analysis\.seed: expected a seed "
                 rf"from 0 to 2\^62 - 1"]),
    design_case("samples-1e12-in-file", sub("  samples: ", "  samples: 1e12 #"),
                [r"d\.yaml: this run needs about [\d.]+ TiB of memory .* more than half this "
                 r"machine's .* --allow-large"]),
    design_case("poses-1e9-in-file", sub("  poses: 256", "  poses: 1e9"),
                [r"d\.yaml: this run needs .* 1,000,000,000 poses\), more than half"]),
    design_case("length-in-furlong", sub("tool: {xyz: [0, 0, 100], units: {length: mm}}",
                                         "tool: {xyz: [0, 0, 1 furlong]}"),
                [rf"d\.yaml:{line_of(PUMA, 'tool: {xyz')}: robot\.tool\.xyz\[2\]: .*'furlong' is "
                 r"not one of the length units m, cm, mm"]),
    design_case("length-in-megametre", sub("dc: +0.2/-0.1 mm", "dc: +0.2/-0.1 Mm"),
                [rf"d\.yaml:{line_of(PUMA, 'dc: +0.2/-0.1 mm')}: tolerances\.transforms\.tool"
                 r"\.dc: .*'Mm' is not one"]),
    design_case("errors-in-one-pass", sub("mass: 17.4 kg", "mass: 17.4 mm",
                                          sub("link5: {dgamma", "lnk5: {dgamma")),
                [rf"d\.yaml:{line_of(PUMA, 'mass: 17.4 kg')}: robot\.masses\.link2\.mass",
                 rf"d\.yaml:{line_of(PUMA, 'link5: {dgamma')}: tolerances\.transforms\.lnk5: "
                 r"unknown transform 'lnk5'; did you mean 'link5'"]),
    design_case("errors-in-one-pass-bad-joint", sub("alpha: 90,  limits: [-160, 160]",
                                                    "alpha: 9 mm, limits: [-160, 160]",
                                                    sub("link5: {dgamma", "lnk5: {dgamma")),
                [r"robot\.kinematics\.joints\[0\]\.alpha", r"tolerances\.transforms\.lnk5: "
                 r"unknown transform"]),
    # ---- URDF (the design names it)
    design_case("urdf-nan-origin", URDF_DESIGN,
                [r"d\.yaml:4: robot\.kinematics\.file: .*arm\.urdf: joint 'j2' origin xyz: "
                 r"expected finite numbers"],
                {"arm.urdf": urdf(GOOD_JOINTS[0], joint("j2", "l1", "l2",
                                                        origin='xyz="0 nan 0.3"'),
                                  GOOD_JOINTS[2])}),
    design_case("urdf-link-child-of-two-joints", URDF_DESIGN,
                [r"arm\.urdf: link 'l2' is the child of two joints, 'j2' and 'j3'"],
                {"arm.urdf": urdf(*GOOD_JOINTS, joint("j3", "base", "l2"))}),
    design_case("urdf-loop", URDF_DESIGN.replace("base: base, tip: tool0", "base: l1, tip: l2"),
                [r"arm\.urdf: .*form a loop"],
                {"arm.urdf": urdf(joint("j1", "l2", "l1"), joint("j2", "l1", "l2"),
                                  links="".join(f'  <link name="{n}"/>\n' for n in
                                                ("l1", "l2")))}),
    design_case("urdf-reversed-limits", URDF_DESIGN,
                [r"arm\.urdf: joint 'j2': limit lower=2 must be below upper=-2"],
                {"arm.urdf": urdf(GOOD_JOINTS[0], joint("j2", "l1", "l2",
                                                        limit='lower="2" upper="-2"'),
                                  GOOD_JOINTS[2])}),
    design_case("urdf-limit-without-lower", URDF_DESIGN,
                [r"arm\.urdf: joint 'j1': a revolute joint needs <limit lower=… upper=…>"],
                {"arm.urdf": urdf(joint("j1", "base", "l1", limit='upper="1"'),
                                  *GOOD_JOINTS[1:])}),
    design_case("urdf-over-16-MiB", URDF_DESIGN,
                [r"arm\.urdf: larger than the 16 MiB limit of a URDF file"],
                setup=lambda tmp: _sparse(tmp / "arm.urdf", 17 * 2 ** 20)),
    design_case("urdf-not-xml", URDF_DESIGN, [r"d\.yaml:4: robot\.kinematics\.file: .*not valid XML"],
                {"arm.urdf": "<robot><link></robot>"}),
    design_case("urdf-entity-expansion", URDF_DESIGN,
                [r"robot\.kinematics\.file: .*arm\.urdf: not valid XML"],
                {"arm.urdf": '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
                             + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">'
                                       for p, c in zip("abcdefgh", "bcdefghi"))
                             + ']><robot name="&i;"></robot>'}),
    design_case("unknown-urdf-link-name", URDF_DESIGN.replace(
        "  default:", "  transforms: {tool1: {da: ±0.1 mm}}\n  default:"),
        [r"d\.yaml:6: tolerances\.transforms\.tool1: unknown transform 'tool1'; did you mean "
         r"'tool'\? \(expected one of: base, link1, tool, l1, l2, tool0\)"], {"arm.urdf": urdf(*GOOD_JOINTS)}),
]


def _sparse(path, size):
    with open(path, "wb") as f:
        f.truncate(size)


BASE_GOOD = '{"kind": "tolerance-check",\n "schema_version": 1,\n "designs": %s}'
# designs on line 3; a figure of the first design on line 6
FIG = '[\n {"name": "PUMA",\n  "figures": {"p95_mm": 1.5,\n               "mean_mm": %s}}]'


def baseline_case(id, text, where, setup=None):
    return Case(id, ["check", "{tmp}/d.yaml", "--baseline", "{tmp}/base.json", "--json",
                     "{tmp}/out.json", "--junit", "{tmp}/out.xml", "--quiet"],
                [r"--baseline .*base\.json: " + w for w in where],
                {"d.yaml": PUMA, **({} if text is None else {"base.json": text})}, setup)


CASES += [
    baseline_case("baseline-a-list", "[]", [r"line 1: expected the JSON object of `tolerance check`"]),
    baseline_case("baseline-not-a-check", '{"designs": []}', [r"line 1: kind: not the JSON"]),
    baseline_case("baseline-designs-5", BASE_GOOD % "5", [r"line 3: designs: expected a list"]),
    baseline_case("baseline-designs-mixed", BASE_GOOD % '[\n  1,\n  "x"]',
                  [r"line 4: designs\[0\]: expected an object",
                   r"line 5: designs\[1\]: expected an object"]),
    baseline_case("baseline-figure-string", BASE_GOOD % (FIG % '"1.0"'),
                  [r"line 6: designs\[0\]\.figures\.mean_mm: expected a finite number, got '1\.0'"]),
    baseline_case("baseline-figure-nan", BASE_GOOD % (FIG % "NaN"),
                  [r"line 6: designs\[0\]\.figures\.mean_mm: expected a finite number, got NaN"]),
    baseline_case("baseline-figure-null", BASE_GOOD % (FIG % "null"),
                  [r"line 6: designs\[0\]\.figures\.mean_mm: expected a finite number, got None"]),
    baseline_case("baseline-figures-a-list", BASE_GOOD % '[{"name": "PUMA",\n  "figures": [1]}]',
                  [r"line 4: designs\[0\]\.figures: expected an object of figures"]),
    baseline_case("baseline-name-a-number", BASE_GOOD % '[\n {"name": 5, "figures": {}}]',
                  [r"line 4: designs\[0\]\.name: expected a string"]),
    baseline_case("baseline-other-schema-version",
                  BASE_GOOD.replace('"schema_version": 1', '"schema_version": 2') % "[]",
                  [r"line 2: schema_version: this tool reads 1, got 2"]),
    baseline_case("baseline-syntax", '{"kind": "tolerance-check",\n "designs": [,]}',
                  [r"line 2 column 14: not valid JSON"]),
    baseline_case("baseline-not-utf8", b'{"kind": "check",\n "x": "\xff"}', [r"line 2: not UTF-8 text"]),
    baseline_case("baseline-over-256-MiB", None, [r"larger than the 256 MiB limit"],
                  setup=lambda tmp: _sparse(tmp / "base.json", 257 * 2 ** 20)),
    baseline_case("baseline-missing", None, [r"cannot read: No such file"]),
    baseline_case("baseline-a-folder", None, [r"cannot read: Is a directory"],
                  setup=lambda tmp: (tmp / "base.json").mkdir()),
    # ---- command-line values
    Case("cli-samples-1e12", ["analyse", EXAMPLES / "puma560.yaml", "--samples", 10 ** 12,
                              "--json", "{tmp}/out.json"],
         [r"puma560\.yaml: this run needs about 69\.\d TiB .* --allow-large"]),
    # (check records an invalid design in its JSON, on purpose: a pipeline reads it)
    Case("cli-check-samples-1e12", ["check", EXAMPLES / "puma560.yaml", "--samples", 10 ** 12],
         [r"puma560\.yaml: this run needs about 69\.\d TiB", r"1 invalid — exit 2"]),
    Case("cli-seed-2^62", ["analyse", EXAMPLES / "puma560.yaml", "--seed", 2 ** 62, "--json",
                           "{tmp}/out.json"], [r"--seed"]),
    Case("cli-scheduler-not-a-url", ["analyse", EXAMPLES / "puma560.yaml", "--scheduler",
                                     "not a url", "--json", "{tmp}/out.json"],
         [r"--scheduler 'not a url': not a scheduler address such as tcp://host:8786"]),
    Case("cli-sobol-n-not-power", ["analyse", EXAMPLES / "puma560.yaml", "--sobol-n", 1000,
                                   "--json", "{tmp}/out.json"], [r"--sobol-n must be a power"]),
    Case("cli-studies-unknown", ["calibrate", EXAMPLES / "puma560.yaml", "--studies", "bogus",
                                 "--json", "{tmp}/out.json"], [r"--studies: unknown bogus"]),
    Case("cli-samples-zero", ["analyse", EXAMPLES / "puma560.yaml", "--samples", 0, "--json",
                              "{tmp}/out.json"], [r"--samples"]),
    # ---- output paths
    Case("out-json-is-a-folder", ["analyse", EXAMPLES / "puma560.yaml", "--json",
                                  "{tmp}/out.json"], [r"cannot write .*out\.json: is a folder"],
         setup=lambda tmp: (tmp / "out.json").mkdir()),
    Case("out-html-is-a-folder", ["analyse", EXAMPLES / "puma560.yaml", "--json", "{tmp}/out.json",
                                  "--html", "{tmp}/out.html"], [r"cannot write .*out\.html: is a folder"],
         setup=lambda tmp: (tmp / "out.html").mkdir()),
    Case("out-junit-is-a-folder", ["check", EXAMPLES / "ur5.yaml", "--json", "{tmp}/c.json",
                                   "--junit", "{tmp}/c.xml"], [r"cannot write .*c\.xml: is a folder"],
         setup=lambda tmp: (tmp / "c.xml").mkdir()),
    Case("out-parent-is-a-file", ["calibrate", EXAMPLES / "puma560.yaml", "--json",
                                  "{tmp}/f/out.json"], [r"cannot write .*out\.json: .*f is a file"],
         files={"f": "x"}),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_exit_2_located_nothing_written(tmp_path, case):
    for name, content in case.files.items():
        if content is None:
            continue
        p = tmp_path / name
        p.write_bytes(content) if isinstance(content, bytes) else p.write_text(content)
    if case.setup:
        case.setup(tmp_path)
    before = {p.name for p in tmp_path.iterdir()}
    args = [str(a).replace("{tmp}", str(tmp_path)) for a in case.args]
    if case.id == "yaml-dev-zero":
        args[1] = "/dev/zero"
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and "internal error" not in r.output
    for pattern in case.where:
        assert re.search(pattern, r.output), (pattern, r.output)
    assert {p.name for p in tmp_path.iterdir()} == before     # no output, no temporary file


# ---- end-of-line CSV (the reader is tolerance/measurements.py)
EOL = (EXAMPLES / "puma560_end_of_line.csv").read_text()
EOL_ROWS = EOL.splitlines()


def eol_case(id, text, where, setup=None, marks=()):
    case = Case(id, ["asbuilt", "{tmp}/d.yaml", "{tmp}/eol.csv", "--json", "{tmp}/out.json",
                     "--html", "{tmp}/out.html", "--quiet"], where,
                {"d.yaml": PUMA, **({} if text is None else {"eol.csv": text})}, setup)
    return pytest.param(case, id=id, marks=marks)


def _row(i, **change):
    """Line i + 1 of the shipped file with columns changed."""
    header = EOL_ROWS[0].split(",")
    cells = EOL_ROWS[i].split(",")
    for k, v in change.items():
        cells[header.index(k)] = v
    return ",".join(cells)


def _with_row(i, **change):
    rows = list(EOL_ROWS)
    rows[i] = _row(i, **change)
    return "\n".join(rows) + "\n"


EOL_CASES = [
    eol_case("eol-not-utf8", EOL.encode().replace(b"SN1000", b"SN1000\xff", 1),
             [r"eol\.csv:2:7: not UTF-8"]),
    eol_case("eol-reading-beyond-the-limits", _with_row(7, J2_deg="300.0"),
             [r"eol\.csv:8:3: row 7: joint J2 \(J2_deg\) reads 300"]),
    eol_case("eol-not-a-number", _with_row(5, x_mm="12,3x"), [r"eol\.csv:6"]),
    eol_case("eol-nan", _with_row(9, y_mm="nan"), [r"eol\.csv:10"]),
    eol_case("eol-missing-column", "\n".join(r.rsplit(",", 1)[0] for r in EOL_ROWS) + "\n",
             [r"eol\.csv:1: .*z_mm"]),
    eol_case("eol-empty", "", [r"eol\.csv"]),
    eol_case("eol-over-256-MiB", None, [r"eol\.csv: larger than the 256 MiB limit"],
             setup=lambda tmp: _sparse(tmp / "eol.csv", 257 * 2 ** 20)),
]


@pytest.mark.parametrize("case", EOL_CASES)
def test_bad_end_of_line_file_exit_2_located_nothing_written(tmp_path, case):
    test_bad_input_exit_2_located_nothing_written(tmp_path, case)
