"""OpenAPI descriptions of the error responses, with examples."""

from __future__ import annotations

from service.schemas import Problem

Responses = dict[int | str, dict[str, object]]
"""A route's `responses=`: by status, its OpenAPI description (a text, examples, the
model: a pydantic class)."""


def problem(status: int, description: str, example: str) -> Responses:
    return {
        status: {
            "model": Problem,
            "description": description,
            "content": {"application/json": {"example": {"detail": example}}},
        }
    }


INVALID: Responses = {
    422: {
        "description": "A field is invalid; each error names it in `loc` and says why in `msg`.",
        "content": {
            "application/json": {
                "example": {
                    "detail": [
                        {
                            "type": "infeasible_leg",
                            "loc": ["body", "waypoints", 1, "duration_s"],
                            "msg": "leg 2 needs at least 50.97 s at the recommended limits; "
                            "45 s was planned",
                            "input": 45,
                            "ctx": {"leg": 2, "t_min_s": 50.97},
                        }
                    ]
                }
            }
        },
    }
}


def merge(*parts: Responses) -> Responses:
    out: Responses = {}
    for p in parts:
        out.update(p)
    return out
