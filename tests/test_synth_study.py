"""The synthetic study writer: effects like the paper's, exact formats, reproducible bytes."""

from __future__ import annotations

import hashlib

import numpy as np

from hopstudy.ingest.sheet import read_sheet
from hopstudy.plan import make_plan
from hopstudy.synth.study import StudyEffects, write_study


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_study_has_the_papers_effects_and_is_reproducible(tmp_path, protocol):
    plan = make_plan(protocol, 20, 12, "auto", 2)
    truth = write_study(tmp_path / "a", plan, protocol, seed=5, effects=StudyEffects(day_sd_j=0, experiment_sd_j=0))
    e = truth.experiments.merge(plan.slots[["experiment_id", "foot_radius_m", "extension_gain", "controller"]])
    j = e.groupby(["foot_radius_m", "extension_gain", "controller"])["true_joules_per_jump"].mean()
    for foot in (0.038, 0.051):
        for gain in (300, 400):
            saving = 1 - j[(foot, gain, "AD")] / j[(foot, gain, "CE")]
            assert 0.09 <= saving <= 0.16
    assert 38 <= j[(0.051, 400, "CE")] <= 42
    foot_effect = j[(0.038, 400, "CE")] - j[(0.051, 400, "CE")]
    gain_effect = abs(j[(0.051, 300, "CE")] - j[(0.051, 400, "CE")])
    assert foot_effect > gain_effect
    measured = truth.experiments["joules_per_jump"].to_numpy(float)
    assert np.all(np.abs(measured - truth.experiments["true_joules_per_jump"]) < 2.3)
    sheet, _ = read_sheet(truth.sheet_path.read_bytes())
    assert len(sheet) == 240 and set(sheet["sheet_code"]) == set(plan.slots["code"])
    again = write_study(tmp_path / "b", plan, protocol, seed=5, effects=StudyEffects(day_sd_j=0, experiment_sd_j=0))
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b") and again.experiments.equals(truth.experiments)
