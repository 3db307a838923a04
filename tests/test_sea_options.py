"""The ``--sea`` text (dhkit.sea.options): a sea state with its seed, or a vessel FMU."""

from __future__ import annotations

import math

import pytest

from dhkit.sea.errors import SeaStateError
from dhkit.sea.options import DEFAULT_SEED, parse_sea_option


def test_a_sea_state_with_and_without_a_seed():
    option = parse_sea_option("hs=2.5,tp=9,seed=4,heading=180")
    assert option.fmu is None and option.seed == 4
    assert option.state.hs == 2.5 and option.state.tp == 9 and option.state.heading == pytest.approx(math.pi)
    assert option.describe() == "Hs 2.5 m, Tp 9 s, seed 4"
    assert parse_sea_option("hs=2,tp=8").seed == DEFAULT_SEED
    assert parse_sea_option("hs=2,tp=8,seed=3,seed=7").seed == 7  # the last one counts


def test_a_vessel_fmu_is_passed_on_whole():
    option = parse_sea_option("fmu=ship.fmu,map=heave:z")
    assert option.state is None and option.fmu == "fmu=ship.fmu,map=heave:z"


@pytest.mark.parametrize(("text", "words"), [("hs=2,tp=8,seed=x", "sea seed: 'x' is not an integer"),
                                             ("hs=2,tp=8,seed=-1", "sea seed: '-1' must be an integer >= 0"),
                                             ("hs=2", "missing tp"), ("hs=2,tp=8,wind=3", "'wind=3'")])
def test_bad_text_is_one_error_naming_the_field(text, words):
    with pytest.raises(SeaStateError, match=words):
        parse_sea_option(text)
