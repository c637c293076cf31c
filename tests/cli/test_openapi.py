"""openapi.yaml is the app's own schema; every route has a summary and an example."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cli.openapi_doc import openapi_schema, openapi_yaml

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_file_is_the_apps_schema() -> None:
    committed = (ROOT / "openapi.yaml").read_text()
    assert yaml.safe_load(committed) == openapi_schema(), (
        "openapi.yaml differs from the app's schema: run `ontime openapi > openapi.yaml`."
    )
    assert committed == openapi_yaml()


def _has_example(node: Any, schemas: dict[str, Any], depth: int = 0) -> bool:
    if depth > 4 or not isinstance(node, dict):
        return False
    if "example" in node or "examples" in node:
        return True
    ref = node.get("$ref")
    if isinstance(ref, str):
        return _has_example(schemas[ref.rsplit("/", 1)[-1]], schemas, depth + 1)
    for key in ("schema", "items"):
        if _has_example(node.get(key), schemas, depth + 1):
            return True
    return any(_has_example(v, schemas, depth + 1) for v in node.get("content", {}).values())


def test_every_operation_has_a_summary_an_id_and_an_example() -> None:
    schema = openapi_schema()
    schemas = schema["components"]["schemas"]
    seen = 0
    for path, item in schema["paths"].items():
        for method, op in item.items():
            seen += 1
            where = f"{method.upper()} {path}"
            assert op.get("summary"), f"{where} has no summary"
            assert op.get("operationId"), f"{where} has no operationId"
            bodies = [op.get("requestBody", {}), *list(op["responses"].values())]
            assert any(_has_example(b, schemas) for b in bodies), f"{where} has no example"
    assert seen == 20  # /history/lateness/causes the last added
