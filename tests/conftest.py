"""Shared test settings.

Property tests are derandomised so that every run (and CI) checks the same cases; set
ONTIME_HYPOTHESIS=wide to explore new random cases, five times as many, by hand.
"""

import os

from hypothesis import settings

settings.register_profile("ontime", derandomize=True, print_blob=True)
settings.register_profile("wide", derandomize=False, max_examples=1000, print_blob=True)
settings.load_profile(os.environ.get("ONTIME_HYPOTHESIS", "ontime"))
