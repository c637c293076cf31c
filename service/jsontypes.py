"""Free JSON: the type of a value whose shape only its reader knows (an event's data, an
OpenAPI document, an example), defined once for the service."""

from __future__ import annotations

from typing import TypeAlias

from pydantic import JsonValue

JSONValue: TypeAlias = JsonValue
"""A JSON value: None, bool, int, float, str, a list of JSON values or an object of them
(pydantic's recursive alias, which both mypy and pydantic's validation understand)."""

JSONObject: TypeAlias = dict[str, JSONValue]
"""A JSON object."""
