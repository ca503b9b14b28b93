"""Protocol validation: the shipped protocol loads; each kind of bad field is rejected by name."""

from __future__ import annotations

import re

import pytest

from hopstudy.errors import HopstudyError
from hopstudy.protocol import parse_protocol, stored_protocol
from tests.conftest import PROTOCOL_PATH

TEXT = PROTOCOL_PATH.read_text()


def test_shipped_protocol_has_the_papers_24_conditions(protocol):
    conds = protocol.conditions()
    assert len(conds) == 24
    assert len({c.condition_id for c in conds}) == 24
    stiff = sorted({c.extension_stiffness_n_per_m for c in conds})
    assert stiff == pytest.approx([835.36, 1091.36])
    ad = sorted({c.ad_coefficient_kg_per_s for c in conds if c.controller == "AD"})
    assert [round(x) for x in ad] == [186, 352, 518, 684, 850]
    ce = [c for c in conds if c.controller == "CE"]
    assert len(ce) == 4 and all(c.ad_coefficient_kg_per_s is None and c.ad_gain is None for c in ce)
    assert conds[0].foot_radius_m == 0.051 and conds[0].extension_gain == 400


def test_hash_names_the_version_and_ignores_comments(protocol):
    same = parse_protocol("# a comment\n" + TEXT)
    assert same.sha256 == protocol.sha256
    changed = parse_protocol(TEXT.replace("jumps = 25", "jumps = 24"))
    assert changed.sha256 != protocol.sha256
    assert changed.conditions()[0].condition_id != protocol.conditions()[0].condition_id
    assert protocol.protocol_id.startswith("roberts-koditschek-2021@")


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("jumps = 25", "jumps = 25\nbananas = 3", "experiment.bananas"),
        ("foot_radius_m = [0.051, 0.038]", "foot_radius_m = [51, 38]", "factors.foot_radius_m"),
        ("foot_radius_m = [0.051, 0.038]", 'foot_radius_m = ["51 mm", "38 mm"]', "factors.foot_radius_m"),
        ("duration_min = 12.0", 'duration_min = "12 min"', "experiment"),
        ("duration_min = 12.0", "duration_min = -12.0", "experiment.duration_min"),
        ("ad_gains = [50, 100, 150, 200, 250]", "ad_gains = []", "factors.ad_gains"),
        ("conversion_voltage_v = 15.4", "conversion_voltage_v = 15400", "battery"),
        ("[conversions.stiffness]\n", "[conversions.stiffnes]\n", "conversions"),
        ('name = "roberts-koditschek-2021"', 'name = ""', "study.name"),
        ("discharge_jumps_min = 20", "discharge_jumps_min = 80", "daily_checks"),
        ("leg_neutral_m = 0.27", "leg_neutral_m = 0.35", "robot"),
        ("alpha = 0.05", "alpha = 5", "analysis.alpha"),
        ("jumps = 25", "jumps = true", "experiment.jumps"),
        ("include_ce = true", "include_ce = false", "include_ce"),
        ("volume_fraction_range = [0.61, 0.63]", "volume_fraction_range = [0.7, 0.6]", "bed.volume_fraction_range"),
        ("height_margin_mm = 10.0", "height_margin_mm = 0.01", "analysis.height_margin_mm"),
        ("height_margin_mm = 10.0", "height_margin_mm = -10.0", "analysis.height_margin_mm"),
        ("height_margin_mm = 10.0", 'height_margin_mm = "10 mm"', "analysis"),
    ],
)
def test_bad_fields_are_rejected_with_their_name(old, new, field):
    assert old in TEXT
    with pytest.raises(HopstudyError) as exc:
        parse_protocol(TEXT.replace(old, new, 1), "p.toml")
    lines = str(exc.value).splitlines()
    assert lines and all(line.startswith("p.toml: field ") for line in lines)
    if field:
        assert any(field in line for line in lines)


def test_every_invalid_field_is_listed_one_line_each():
    text = TEXT.replace("start_mark_m = 0.42", "start_mark_m = 42", 1).replace("alpha = 0.05", "alpha = 5", 1)
    with pytest.raises(HopstudyError) as exc:
        parse_protocol(text, "p.toml")
    lines = str(exc.value).splitlines()
    assert len(lines) == 2 and "more" not in str(exc.value)
    assert lines[0].startswith("p.toml: field experiment.start_mark_m: start_mark_m = 42.0 is outside")
    assert lines[1].startswith("p.toml: field analysis.alpha: ")


def test_missing_conversion_is_a_contradiction_named():
    text = re.sub(r"\[conversions.damping\][^\[]*", "", TEXT)
    with pytest.raises(HopstudyError, match=r"conversions.damping: required field is missing"):
        parse_protocol(text, "p.toml")


def test_toml_syntax_error_names_the_file():
    with pytest.raises(HopstudyError, match=r"^bad.toml: not valid TOML"):
        parse_protocol("[study\nname=1", "bad.toml")


def test_the_height_margin_is_declared_not_defaulted():
    """A non-inferiority margin is a choice of the plan: leaving it out names the field, and a protocol
    version stored without it (an older hopstudy) says so in one line per field plus the way out."""
    text = TEXT.replace("height_margin_mm = 10.0\n", "", 1)
    assert text != TEXT
    with pytest.raises(HopstudyError, match=r"^p.toml: field analysis.height_margin_mm: required field is missing$"):
        parse_protocol(text, "p.toml")
    content = parse_protocol(TEXT).model_dump(mode="json")
    assert content["analysis"]["height_margin_mm"] == 10.0
    del content["analysis"]["height_margin_mm"]
    with pytest.raises(HopstudyError) as exc:
        stored_protocol(content, "wh.duckdb: stored protocol")
    lines = str(exc.value).splitlines()
    assert lines[0] == "wh.duckdb: stored protocol: field analysis.height_margin_mm: required field is missing"
    assert len(lines) == 2 and "older hopstudy" in lines[1]
