"""Optimised measurement poses kept between runs (calibration.selection_cache):
a kept selection is the selection (select_poses run here), a change of any
input computes it afresh, a broken entry is ignored, nothing half-written
is left behind."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration import selection_cache, studies
from calibration.poses import select_poses
from calibration.studies import Simulator
from tolerance.sampling import Stream, block_rng, workspace_poses

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def design(tmp_path, monkeypatch):
    monkeypatch.setenv("TOLERANCE_CACHE_DIR", str(tmp_path / "cache"))
    text = (ROOT / "examples/puma560.yaml").read_text()
    assert "candidates: 2000" in text
    p = tmp_path / "d.yaml"
    p.write_text(text.replace("candidates: 2000", "candidates: 150"))
    return tolerance.load_design(p)


def _entries(tmp_path):
    return sorted((tmp_path / "cache" / "selections").glob("*"))


def test_a_kept_selection_is_the_selection(design, tmp_path, monkeypatch):
    sim = Simulator(design)
    case = sim.base_case()
    first = sim.measurement_poses(case)
    entries = _entries(tmp_path)
    assert len(entries) == 1 and entries[0].suffix == ".npy"          # no temporary left
    # the reference: select_poses on the same candidates, run here
    cands = workspace_poses(case.region, case.candidates, "random", seed=sim.seed,
                            stream=Stream.CANDIDATE_POSES)
    ref = select_poses(sim.chain, cands, case.measurements, index=case.index,
                       measure=case.measure, noise_position=case.noise_position,
                       noise_orientation=case.noise_orientation, max_sweeps=10,
                       rng=block_rng(sim.seed, Stream.CALIBRATION_POSES, 0),
                       **sim.compliance_arguments(case, cands))
    assert np.array_equal(first, cands[ref.indices])

    def no_selection(*a, **k):
        raise AssertionError("selected again")
    monkeypatch.setattr(studies, "select_poses", no_selection)
    again = Simulator(design).measurement_poses(case)                  # another run: kept
    assert np.array_equal(again, first)
    # another noise is another selection problem: computed afresh
    with pytest.raises(AssertionError, match="selected again"):
        Simulator(design).measurement_poses(dataclasses.replace(case, noise_position=1e-4))


def test_a_broken_entry_is_ignored(design, tmp_path):
    case = Simulator(design).base_case()
    first = Simulator(design).measurement_poses(case)
    (entry,) = _entries(tmp_path)
    for junk in (b"not a numpy file", None):
        if junk is None:                     # well-formed, but not a selection of these candidates
            np.save(entry, np.arange(case.measurements)[::-1])
        else:
            entry.write_bytes(junk)
        assert np.array_equal(Simulator(design).measurement_poses(case), first)
    key_idx = np.load(entry)
    assert selection_cache.load(entry.stem, case.measurements, case.candidates) is not None
    assert np.all(np.diff(key_idx) > 0)
