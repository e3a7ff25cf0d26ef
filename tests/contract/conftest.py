"""Fixtures for the dbc package tests.

The inline DBCs used by the contract tests are derived from two small fixture files in
``data/`` (one and two robots, no comments) by exact text replacements, so each test shows the
one line it breaks.
"""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

import dbc

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def codec() -> dbc.Codec:
    """The packaged DBC, loaded with the default path."""
    return dbc.load_file()


@pytest.fixture(scope="session")
def cantools_db() -> cantools.database.can.Database:
    """An independent strict cantools parse of the packaged DBC."""
    return cantools.database.load_file(str(dbc.default_dbc_path()), strict=True)


@pytest.fixture(scope="session")
def one_robot_text() -> str:
    """A valid contract DBC with one robot."""
    return (DATA / "minimal_1robot.dbc").read_text(encoding="cp1252")


@pytest.fixture(scope="session")
def two_robots_text() -> str:
    """A valid contract DBC with two robots."""
    return (DATA / "minimal_2robots.dbc").read_text(encoding="cp1252")
