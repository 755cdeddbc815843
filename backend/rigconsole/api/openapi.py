"""Document the error answers in OpenAPI: every route lists the error codes it can return, each
with the shared :class:`ErrorBody` (422: :class:`ValidationErrorBody`, not FastAPI's default
``HTTPValidationError``, which is not what the console sends).

The codes a route can return follow from what it depends on, so they are derived, not copied:
a token (401), an operator token (403), the control lease (409), a body (413, 422), any
parameter (422), a rate limit (429). Route-specific codes (404 unknown id, 409 state conflict,
503 device fault) are declared on the route with :func:`errors`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any

from fastapi import FastAPI, routing
from fastapi.dependencies.models import Dependant
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel

from rigconsole.api import deps
from rigconsole.api.schemas import ErrorBody, ValidationErrorBody

_REF = "#/components/schemas/"

DESCRIPTIONS: dict[int, str] = {
    401: "no token, or an unknown one",
    403: "a supervisor token: read-only",
    404: "no such resource",
    409: "a state conflict (not homed, busy, scan running, the control lease held by another)",
    413: "the body is larger than limits.max_body_bytes (imports: limits.max_import_bytes)",
    422: "a value was refused: which field and why",
    429: "too many costly requests from this client: retry after Retry-After seconds",
    503: "a device fault, or the service is off",
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for a route: these codes, each with the shared error body."""
    return {code: _response(code) for code in codes}


def _response(code: int) -> dict[str, Any]:
    name = (ValidationErrorBody if code == 422 else ErrorBody).__name__
    out: dict[str, Any] = {
        "description": DESCRIPTIONS.get(code, "error"),
        "content": {"application/json": {"schema": {"$ref": f"{_REF}{name}"}}},
    }
    if code == 429:
        out["headers"] = {
            "Retry-After": {
                "description": "seconds until a request will be accepted",
                "schema": {"type": "integer", "minimum": 1},
            }
        }
    if code == 401:
        out["headers"] = {
            "WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}
        }
    return out


def _calls(dependant: Dependant) -> Iterator[Callable[..., Any]]:
    for dep in dependant.dependencies:
        if dep.call is not None:
            yield dep.call
        yield from _calls(dep)


def codes_for(route: APIRoute) -> set[int]:
    """The error codes a route can return because of what it depends on."""
    calls = set(_calls(route.dependant))
    codes: set[int] = set()
    if deps.caller_role in calls:
        codes.add(401)
    if deps.any_operator in calls:
        codes.add(403)
    if deps.operator_role in calls:
        codes.add(409)
    if getattr(route.endpoint, "rate_limited", False) or any(
        getattr(c, "rate_limited", False) for c in calls
    ):
        codes.add(429)
    d = route.dependant
    has_params = bool(d.path_params or d.query_params or d.header_params or d.cookie_params)
    if route.body_field is not None or has_params or _flat_params(d):
        codes.add(422)
    if route.body_field is not None:
        codes.update({413, 422})
    return codes


def _flat_params(dependant: Dependant) -> bool:
    return any(
        dep.path_params or dep.query_params or dep.header_params or _flat_params(dep)
        for dep in dependant.dependencies
    )


def document_errors(app: FastAPI, extra_schemas: tuple[type[BaseModel], ...] = ()) -> None:
    """Serve an OpenAPI where every API route lists its derived error codes with the one
    error body (the 422 too), and publish the error bodies and ``extra_schemas`` (models no
    route returns directly, e.g. the /ws/state message) under components.schemas."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            for route, path, methods in _api_routes(app):
                operations = schema["paths"].get(path, {})
                for method in methods:
                    responses = operations.get(method.lower(), {}).get("responses")
                    if responses is None:
                        continue
                    for code in sorted(codes_for(route)):
                        if code == 422 or str(code) not in responses:
                            responses[str(code)] = _response(code)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            models: tuple[type[BaseModel], ...] = (ErrorBody, ValidationErrorBody, *extra_schemas)
            for model in models:
                found = model.model_json_schema(ref_template=_REF + "{model}", mode="serialization")
                for name, sub in found.pop("$defs", {}).items():
                    components.setdefault(name, sub)
                components[model.__name__] = found
            _drop_unused(schema, ("HTTPValidationError", "ValidationError"))
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def _api_routes(app: FastAPI) -> Iterator[tuple[APIRoute, str, set[str]]]:
    for context in routing.iter_route_contexts(app.routes):
        route = context.original_route
        if isinstance(route, APIRoute) and route.include_in_schema:
            path = getattr(context, "path_format", "") or route.path_format
            methods: set[str] = set(getattr(context, "methods", None) or route.methods or ())
            yield route, path, methods


def _drop_unused(schema: dict[str, Any], names: tuple[str, ...]) -> None:
    """Remove FastAPI's default validation schemas once nothing refers to them."""
    components = schema["components"]["schemas"]
    for name in names:
        rest = {k: v for k, v in schema.items() if k != "components"}
        others = {k: v for k, v in components.items() if k != name}
        if f'"{_REF}{name}"' not in json.dumps([rest, others]):
            components.pop(name, None)
