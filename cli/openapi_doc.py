"""The app's OpenAPI schema as the YAML text committed in openapi.yaml."""

from __future__ import annotations

from typing import Any

import yaml

from service.app import create_app
from service.settings import Settings


def openapi_schema() -> dict[str, Any]:
    # The schema does not depend on the settings; these never start anything.
    schema: dict[str, Any] = create_app(Settings()).openapi()
    schema["info"]["version"] = (
        "0.1.0" if "+" in schema["info"]["version"] else schema["info"]["version"]
    )
    return schema


def openapi_yaml() -> str:
    text: str = yaml.safe_dump(openapi_schema(), sort_keys=False, allow_unicode=True, width=100)
    return text
