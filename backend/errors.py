"""Uniform error bodies (:class:`~backend.schemas.ErrorOut`), never plain text.

- 422: ``{"detail": "<field>: <message>", "errors": [{"field", "message"}]}``: every refused
  field in the dotted/indexed form a client sent (``scores[0].score``) with what is allowed.
- 400/401/403/404/409 (and 405, 413, …): ``{"detail": "<one sentence>"}``. A path id out of
  the database's range (:data:`~backend.schemas.RowIdParam`) names no row: 404.
- 5xx: ``{"detail": …, "request_id": …}``. An unhandled exception becomes a 500 of that shape
  and is logged (logger ``backend.errors``) with the request id and the traceback.

Every HTTP response carries ``X-Request-ID`` (:class:`RequestIds`): the client's own when it
sent a well-formed one (1–128 of ``A-Z a-z 0-9 . _ ~ : -``), else one generated for the
request. :func:`error_responses` and :func:`install_error_handlers` document all this in the
OpenAPI schema.
"""

from __future__ import annotations

import copy
import logging
import re
import uuid
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from fastapi.utils import is_body_allowed_for_status_code
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.schemas import ROW_ID_RANGE, ErrorOut

log = logging.getLogger(__name__)

_LOCATION_ROOTS = {"body", "query", "path", "header", "cookie"}
REQUEST_ID_HEADER = "X-Request-ID"
_WELL_FORMED_ID = re.compile(r"[A-Za-z0-9._~:-]{1,128}", re.ASCII)


class FieldError(Exception):
    """A request value that passed schema validation but is semantically wrong (HTTP 422)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def field_path(loc: Sequence[str | int]) -> str:
    """``("body", "scores", 0, "score")`` -> ``"scores[0].score"`` (the root location dropped)."""
    parts = list(loc)
    if len(parts) > 1 and parts[0] in _LOCATION_ROOTS:
        parts = parts[1:]
    out = ""
    for part in parts:
        if part == "[key]":  # pydantic's marker of a refused mapping key: the key is the field
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "body"


def _message(error: dict[str, Any]) -> str:
    kind = error.get("type", "")
    if kind == "missing":
        return "is required"
    if kind == "extra_forbidden":
        return "is not an allowed field"
    if kind == "string_unicode":
        return "must not contain control characters: a lone surrogate (U+D800–U+DFFF)"
    if kind == "json_invalid":
        loc = tuple(error.get("loc", ()))
        at = f" at character {loc[-1]}" if loc and isinstance(loc[-1], int) else ""
        return f"is not valid JSON{at} ({error.get('ctx', {}).get('error', 'parse error')})"
    return str(error.get("msg", "is invalid"))


def unprocessable(errors: list[dict[str, str]]) -> JSONResponse:
    """A 422 response listing ``errors`` (each with ``field`` and ``message``)."""
    detail = "; ".join(f"{e['field']}: {e['message']}" for e in errors)
    return JSONResponse(status_code=422, content={"detail": detail, "errors": errors})


def _field(error: dict[str, Any]) -> str:
    loc = tuple(error.get("loc", ()))
    if error.get("type") == "json_invalid":
        return "body"  # pydantic's location is (body, character offset), not a field
    return field_path(loc)


def _missing_row(errors: Sequence[Any]) -> JSONResponse | None:
    """A 404 for the first path id out of the database's range, if any."""
    for error in errors:
        loc = tuple(error.get("loc", ()))
        if error.get("type") == ROW_ID_RANGE and len(loc) == 2 and loc[0] == "path":
            noun = str(loc[1]).removesuffix("_id").replace("_", " ")
            value = error.get("ctx", {}).get("value", error.get("input"))
            return JSONResponse(status_code=404, content={"detail": f"no {noun} {value}"})
    return None


async def _validation_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    missing = _missing_row(exc.errors())
    if missing is not None:
        return missing
    errors = [{"field": _field(e), "message": _message(e)} for e in exc.errors()]
    return unprocessable(errors)


async def _field_error_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, FieldError)
    return unprocessable([{"field": exc.field, "message": exc.message}])


def request_id(scope: Scope) -> str | None:
    """The id :class:`RequestIds` gave this request (None outside it)."""
    found = scope.get("state", {}).get("request_id")
    return found if isinstance(found, str) else None


async def _http_error_handler(request: Request, exc: Exception) -> Response:
    """``{"detail": …}`` (as FastAPI's), plus the request id for a 5xx, which is logged."""
    assert isinstance(exc, StarletteHTTPException)
    headers = getattr(exc, "headers", None)
    if not is_body_allowed_for_status_code(exc.status_code):
        return Response(status_code=exc.status_code, headers=headers)
    content: dict[str, Any] = {"detail": exc.detail}
    if exc.status_code >= 500:
        rid = request_id(request.scope)
        content["request_id"] = rid
        log.warning(
            "request %s: %s %s answered %d: %s",
            rid,
            request.method,
            request.url.path,
            exc.status_code,
            exc.detail,
        )
    return JSONResponse(content, status_code=exc.status_code, headers=headers)


class RequestIds:
    """ASGI middleware: a request id for every HTTP request (``scope["state"]["request_id"]``,
    the ``X-Request-ID`` response header), and a JSON 500 naming it for any exception nothing
    else handled, logged with the traceback. Websocket and lifespan scopes pass through."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        incoming = next(
            (v.decode("latin-1") for k, v in scope["headers"] if k == b"x-request-id"), ""
        )
        rid = incoming if _WELL_FORMED_ID.fullmatch(incoming) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = rid
        started = False

        async def send_with_id(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                headers = [
                    (k, v) for k, v in message.get("headers", []) if k.lower() != b"x-request-id"
                ]
                headers.append((b"x-request-id", rid.encode("latin-1")))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception:
            log.exception("request %s: %s %s failed", rid, scope.get("method"), scope.get("path"))
            if started:  # the answer is under way: the server can only drop the connection
                raise
            body = {
                "detail": f"internal server error (logged with request id {rid})",
                "request_id": rid,
            }
            await JSONResponse(body, status_code=500)(scope, receive, send_with_id)


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` of a router or route: each status code documented with
    :class:`~backend.schemas.ErrorOut`."""
    return {code: {"model": ErrorOut, "description": _DESCRIPTIONS[code]} for code in codes}


_DESCRIPTIONS = {
    400: "Bad request (e.g. a host name the studio does not serve)",
    401: "No token: send `Authorization: Bearer <token>`",
    403: "The token may not do this",
    404: "No such resource",
    409: "Conflicts with the resource's current state",
    422: "A refused request value; `errors` names each field",
    500: "Internal server error; `request_id` names it in the log",
    503: "A service the request needs is unavailable",
}


def document_errors(schema: dict[str, Any]) -> dict[str, Any]:
    """An OpenAPI schema with FastAPI's default 422 body (a list of pydantic errors, which the
    studio never sends) replaced by :class:`~backend.schemas.ErrorOut`; idempotent."""
    error_ref = {"$ref": "#/components/schemas/ErrorOut"}
    for path in schema.get("paths", {}).values():
        for operation in path.values():
            responses = operation.get("responses", {})
            if "422" in responses:
                responses["422"] = {
                    "description": _DESCRIPTIONS[422],
                    "content": {"application/json": {"schema": error_ref}},
                }
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components.pop("HTTPValidationError", None)
    components.pop("ValidationError", None)
    if "ErrorOut" not in components:
        model = ErrorOut.model_json_schema(ref_template="#/components/schemas/{model}")
        components.update(model.pop("$defs", {}))
        components["ErrorOut"] = model
    return schema


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers that produce the bodies described in the module docstring, the
    request-id middleware (add it after every other middleware: it must be the outermost)
    and the OpenAPI schema's error bodies."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(FieldError, _field_error_handler)
    app.add_exception_handler(StarletteHTTPException, _http_error_handler)
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            key = _schema_key(app)
            if key not in _SCHEMAS:
                _SCHEMAS[key] = document_errors(generate())
            app.openapi_schema = copy.deepcopy(_SCHEMAS[key])
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


_SCHEMAS: dict[tuple[Any, ...], dict[str, Any]] = {}
"""The OpenAPI schemas built in this process, by :func:`_schema_key`: building one takes about
half a second, and every app of the same routes has the same schema (a process that creates
many apps, like the test suite, builds it once)."""


def _schema_key(app: FastAPI) -> tuple[Any, ...]:
    """What an app's OpenAPI schema is made of: its metadata and every documented route (path,
    methods, endpoint function, response model, status code)."""
    routes = tuple(
        (r.path, frozenset(r.methods or ()), r.endpoint, r.response_model, r.status_code)
        for r in app.routes
        if isinstance(r, APIRoute) and r.include_in_schema
    )
    return (app.title, app.version, app.summary, app.openapi_version, routes)
