"""The as-built terminal summary names what explains the spread before the
inputs that are off only through overlapping footprints."""
from tolerance.cli.summary import print_asbuilt


def _data():
    row = lambda name, off, f: {"input": name, "tolerance": "±0.05 mm", "off": off,
                                "band_factor": f, "variance_ratio": 2.0, "p_spread": 1e-9,
                                "offset": 0.0, "offset_unit": "mm", "p_centre": 0.5}
    return {"design": {"name": "arm"}, "as_built": {
        "holding": False, "robots": 30, "directions_judged": 25,
        "mean_test": {"chi2": 20.0, "dof": 25, "p": 0.7},
        "spread_test": {"chi2": 900.0, "dof": 725, "p": 1e-6, "ratio": 1.24},
        "mean_shift": {}, "widest_directions": [],
        "inputs": [row("link1.dc", True, 3.33), row("link3.dalpha", True, 2.76),
                   row("tool.da", False, 1.0)],
        "attribution": [{"input": "link3.dalpha", "tolerance": "±0.01 deg", "band_factor": 2.76,
                         "p": 1e-12, "indistinguishable_from": []}],
        "robots_out_of_family": [], "notes": []}}


def test_attribution_first_overlaps_without_their_own_band(capsys):
    print_asbuilt(_data())
    text = capsys.readouterr().out
    assert text.index("the spread is explained by: link3.dalpha") < text.index("link1.dc")
    assert "×3.33" not in text and "link1.dc built" not in text
    assert "overlap the above" in text
