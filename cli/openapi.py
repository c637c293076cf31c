"""`ontime openapi`: print the app's OpenAPI schema as YAML (what openapi.yaml holds)."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "openapi", help="print the REST API's OpenAPI schema (YAML)"
    )
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from cli.openapi_doc import openapi_yaml

    print(openapi_yaml(), end="")
    return 0
