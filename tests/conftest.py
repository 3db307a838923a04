"""Fixtures shared across the test modules."""

from __future__ import annotations

import pytest

import dhkit


@pytest.fixture(scope="session")
def youbot():
    return dhkit.load_robot("youbot")


@pytest.fixture(scope="session")
def knuckle():
    return dhkit.load_robot("knuckle")
