"""Shared test settings.

`pytest --db postgresql` keeps the service tests' history (every in-process service's and
test server's) on a real PostgreSQL instead of SQLite (tests/service/pg.py).

Property tests are derandomised so that every run (and CI) checks the same cases; set
ONTIME_HYPOTHESIS=wide to explore new random cases, five times as many, by hand.
"""

import os

import pytest
from hypothesis import settings

settings.register_profile("ontime", derandomize=True, print_blob=True)
settings.register_profile("wide", derandomize=False, max_examples=1000, print_blob=True)
settings.load_profile(os.environ.get("ONTIME_HYPOTHESIS", "ontime"))


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--db",
        choices=("sqlite", "postgresql"),
        default="sqlite",
        help="the history the service tests run on: an SQLite file each (default) or a "
        "database each on a PostgreSQL started for the session (tests/service/pg.py)",
    )
