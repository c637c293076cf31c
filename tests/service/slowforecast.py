"""A forecast pool's job held at a gate: a forecast as slow as the test wants it."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from service.fleet.forecastpool import ModelBlob, Result, run_chains
from service.fleet.forecasts import ChainJob

GATE_WAIT_S = 60.0  # [s] wall: a gate never opened fails the forecast rather than hang


def gated_chains(
    gate: str, blob: ModelBlob, samples: int, jobs: Sequence[ChainJob]
) -> list[Result]:
    """`run_chains` once the file `gate` exists; `gate`.entered tells that one waits."""
    Path(gate + ".entered").touch()
    waited = time.monotonic() + GATE_WAIT_S
    while not Path(gate).exists():
        if time.monotonic() > waited:
            raise TimeoutError(f"the gate {gate} was never opened")
        time.sleep(0.005)
    return run_chains(blob, samples, jobs)
