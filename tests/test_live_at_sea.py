"""A live run's plant (dhkit.live.at_sea): the choices checked before anything is built, the swing feed."""

from __future__ import annotations

import pytest

from dhkit.errors import DHKitError
from dhkit.live.at_sea import at_sea_setup, compensator_for, with_swing


def test_the_kinematic_plant_on_fixed_ground_is_none(youbot, knuckle):
    assert at_sea_setup(youbot, "kinematic", None) is None
    assert compensator_for(youbot, "tip+winch", "earth") is None  # fixed ground: nothing to compensate
    assert compensator_for(knuckle, "tip", "earth").mode == "tip"
    assert compensator_for(knuckle, "tip+winch", "vessel").mode == "off"  # the deck frame: nothing compensated


@pytest.mark.parametrize(("robot", "args", "words"), [
    ("knuckle", ("bullet", None), "--plant 'bullet' is not one of kinematic, mujoco"),
    ("knuckle", ("kinematic", None, "off", "earth", "mru5"), "--mru needs --sea"),
    ("knuckle", ("mujoco", "hs=2,tp=8", "all"), "--compensation 'all'"),
    ("knuckle", ("mujoco", "hs=2,tp=8", "tip", "deck"), "--frame 'deck'"),
    ("youbot", ("mujoco", "hs=2,tp=8"), "no <mount>"),
    ("knuckle", ("mujoco", "hs=2,tp=8,seed=x"), "sea seed"),
])
def test_bad_choices_are_refused_before_a_plant_is_built(request, robot, args, words):
    with pytest.raises(DHKitError, match=words):  # InvalidParameterError, or the sea's SeaStateError
        at_sea_setup(request.getfixturevalue(robot), *args)


def test_the_plant_on_a_sea_and_its_swing_feed(knuckle):
    at_sea = at_sea_setup(knuckle, "kinematic", "hs=2.5,tp=9,seed=4", "tip+winch", "earth", "mru5")
    assert at_sea.description == "Hs 2.5 m, Tp 9 s, seed 4; compensation tip+winch, earth frame; MRU mru5"
    assert at_sea.compensator.mode == "tip+winch" and at_sea.plant.vessel_motion is not None
    got = []

    class Controller:
        def receive_swing(self, swing):
            got.append(swing)

    feed = with_swing(Controller(), at_sea.plant, got.append)
    feed("mru sample")
    assert got[0] == "mru sample" and got[1].length > 0  # the MRU passed on, then the hook's swing
