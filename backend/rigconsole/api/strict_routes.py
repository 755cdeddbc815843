"""Strictness the router does not give: unknown query parameters are refused, and a method a
resource does not have is a 405 naming exactly the methods it has.

- A query parameter the route does not declare (``?limt=5``), or a single-valued one given
  twice (``?after_id=1&after_id=2``), is a 422 naming it: a typo is not silently ignored.
- ``Allow`` lists the methods of the resource asked for. Where a literal path and a
  parameterized sibling both match (``/api/scans/import`` and ``/api/scans/{scan_id}``) the
  literal one is the resource, so ``GET /api/scans/import`` is a 405, not a 422 about
  ``scan_id``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, HTTPException, routing, status
from fastapi.dependencies.models import Dependant
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from starlette.requests import HTTPConnection


@dataclass(frozen=True)
class _Resource:
    regex: re.Pattern[str]
    literal: bool
    methods: frozenset[str]


class RouteTable:
    """The app's HTTP routes by path, for ``Allow`` and the literal-path rule."""

    def __init__(self, app: FastAPI) -> None:
        resources: list[_Resource] = []
        for context in routing.iter_route_contexts(app.routes):
            regex = getattr(context, "path_regex", None)
            methods = getattr(context, "methods", None)
            path = getattr(context, "path", None) or ""
            if regex is None or not methods:
                continue
            resources.append(_Resource(regex, "{" not in path, frozenset(methods)))
        self._resources = resources
        self._declared: dict[int, dict[str, bool]] = {}

    def declared_query(self, route: APIRoute) -> dict[str, bool]:
        """Declared query parameter names -> whether the parameter takes several values."""
        found = self._declared.get(id(route))
        if found is None:
            found = self._declared[id(route)] = _declared_query(route)
        return found

    def allowed(self, path: str) -> frozenset[str]:
        """The methods of the resource at ``path`` (literal routes first)."""
        matches = [r for r in self._resources if r.regex.match(path)]
        literal = [r for r in matches if r.literal]
        chosen = literal or matches
        methods: set[str] = set()
        for r in chosen:
            methods |= r.methods
        if "GET" in methods:
            methods.add("HEAD")
        return frozenset(methods)

    def literal_refuses(self, path: str, method: str) -> frozenset[str] | None:
        """The literal resource's methods if ``path`` is a literal resource without ``method``."""
        literal = [r for r in self._resources if r.literal and r.regex.match(path)]
        if not literal:
            return None
        methods = self.allowed(path)
        return None if method in methods else methods


def route_table(app: FastAPI) -> RouteTable:
    table: RouteTable | None = getattr(app.state, "route_table", None)
    if table is None:
        table = app.state.route_table = RouteTable(app)
    return table


def allow_header(methods: frozenset[str]) -> dict[str, str]:
    return {"Allow": ", ".join(sorted(methods))}


def _declared_query(route: APIRoute) -> dict[str, bool]:
    out: dict[str, bool] = {}

    def walk(dependant: Dependant) -> None:
        for param in dependant.query_params:
            annotation: Any = getattr(param.field_info, "annotation", None)
            out[param.alias] = getattr(annotation, "__origin__", None) in (list, tuple, set)
        for sub in dependant.dependencies:
            walk(sub)

    walk(route.dependant)
    return out


def strict_request(request: HTTPConnection) -> None:
    """App-wide dependency: the literal-path 405 and unknown or repeated query parameters
    (HTTP only: WebSockets have their own query parameters)."""
    if request.scope["type"] != "http":
        return
    table = route_table(request.app)
    refused = table.literal_refuses(request.url.path, request.scope["method"])
    if refused is not None:
        raise HTTPException(
            status.HTTP_405_METHOD_NOT_ALLOWED, "Method Not Allowed", headers=allow_header(refused)
        )
    route = request.scope.get("route")
    if not isinstance(route, APIRoute) or not route.include_in_schema:
        return  # pages (/, /state-view) take what a browser sends
    declared = table.declared_query(route)
    problems: list[dict[str, Any]] = []
    for name in dict.fromkeys(request.query_params.keys()):
        if name not in declared:
            problems.append(_issue(name, "unknown query parameter", "extra_forbidden"))
        elif not declared[name] and len(request.query_params.getlist(name)) > 1:
            problems.append(_issue(name, "given more than once", "repeated"))
    if problems:
        raise RequestValidationError(problems)


def _issue(name: str, msg: str, kind: str) -> dict[str, Any]:
    return {"loc": ("query", name), "msg": msg, "type": kind}
