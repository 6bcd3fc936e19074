"""Request bodies: JSON parsed in a worker thread, and the request's size limits set for the schemas.

FastAPI parses a JSON body with ``await request.json()`` on the event loop, even for a sync
endpoint: a 50 MB body held every other request (``/healthz`` included) for about 2 s.
:class:`BodyRoute` (the ``route_class`` of every ``/api/v1`` router) hands FastAPI a
:class:`ThreadedJSONRequest`, whose ``json()`` parses bodies of :data:`THREAD_PARSE_BYTES`
or more in a worker thread, with number hooks that let the event loop take the GIL every
few milliseconds (:func:`parse_json_yielding`; ``json.loads`` alone would hold it to the
end, thread or not). The bytes were already read under the size limit
(``HILSTAB_MAX_UPLOAD_BYTES``, :mod:`app.api.limits`: from Content-Length before
anything is read, and counted as the body streams in). Errors keep their answers: invalid
JSON is FastAPI's ``json_invalid`` (422 naming ``body``), a body that is not UTF-8 its
400 wrapping the ``UnicodeDecodeError`` (422 naming ``body``, :mod:`app.api.errors`).

The route also applies the server's limits to the schemas validated for the request
(:mod:`app.domains.size_limits`), so a model over ``HILSTAB_MAX_STATES`` is refused on
the lengths of the decoded lists, before pydantic builds its floats or numpy its arrays.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any

import anyio.to_thread
from fastapi import Request, Response
from fastapi.routing import APIRoute

from app.domains.errors import RequestValidationFailed
from app.domains.size_limits import SizeLimits, size_limits

#: Bodies at least this long are parsed in a worker thread (smaller ones parse in well under 1 ms).
THREAD_PARSE_BYTES = 64 * 1024


def _parse_float(text: str) -> float:
    """A JSON number with a fraction or exponent (the default, in Python: see below)."""
    return float(text)


def _parse_int(text: str) -> int:
    """A JSON integer (the default, in Python: see below)."""
    return int(text)


def parse_json_yielding(body: bytes) -> Any:
    """``json.loads(body)`` (same encodings, values and errors), letting other threads run meanwhile.

    The number hooks are written in Python: the C scanner calls them through the interpreter,
    which hands the GIL to the event loop every switch interval (5 ms). ``json.loads`` alone is
    one C call that holds the GIL from start to end, in whatever thread it runs (measured: a
    32 MB matrix body stalled the other thread 420 ms with it, 27 ms with the hooks, at 1.5x
    the parse time; an all-integer body parses about 2.5x slower). One decoder per call: a
    scanner's key memo is not shared between threads that interleave.
    """
    decoder = json.JSONDecoder(parse_float=_parse_float, parse_int=_parse_int)
    return decoder.decode(body.decode(json.detect_encoding(body), "surrogatepass"))


async def read_json(request: Request) -> Any:
    """The decoded JSON body of a route that reads its body by hand; 422 naming ``body`` when it is not JSON."""
    raw = await request.body()
    try:
        if len(raw) >= THREAD_PARSE_BYTES:
            return await anyio.to_thread.run_sync(parse_json_yielding, raw)
        return json.loads(raw)
    except json.JSONDecodeError as exc:
        raise RequestValidationFailed(f"the body is not valid JSON: {exc.msg}", field="body") from None
    except ValueError as exc:  # UnicodeDecodeError included
        raise RequestValidationFailed(f"the body is not valid UTF-8 JSON: {exc}", field="body") from None


class ThreadedJSONRequest(Request):
    """A request whose ``json()`` parses a large body in a worker thread."""

    async def json(self) -> Any:
        """The decoded body (cached), as :meth:`starlette.requests.Request.json`."""
        if not hasattr(self, "_json"):
            body = await self.body()
            if len(body) >= THREAD_PARSE_BYTES:
                self._json = await anyio.to_thread.run_sync(parse_json_yielding, body)
            else:
                self._json = json.loads(body)
        return self._json


class BodyRoute(APIRoute):
    """An API route that parses JSON off the event loop and applies the request's size limits."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        """FastAPI's handler, given a :class:`ThreadedJSONRequest` inside the server's limits."""
        handler = super().get_route_handler()

        async def route_handler(request: Request) -> Response:
            settings = request.app.state.settings
            with size_limits(SizeLimits(max_states=settings.MAX_STATES)):
                return await handler(ThreadedJSONRequest(request.scope, request.receive, request._send))

        return route_handler
