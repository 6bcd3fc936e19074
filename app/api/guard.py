"""The request guard: what is checked before a request reaches a route, and the heavy-work budget.

One pure-ASGI middleware, outermost, so that nothing here reads a body:

1. **Host** must be in ``HILSTAB_ALLOWED_HOSTS`` (DNS rebinding): else 400 ``InvalidHost``.
   A NUL character in the path or a query parameter is a 422 naming it (PostgreSQL refuses
   it, SQLite cuts the string there: one answer on both).
2. **Cross-site writes**: an unsafe method (POST, PUT, PATCH, DELETE) whose ``Origin`` is
   another origin, or whose ``Sec-Fetch-Site`` is ``cross-site``, is refused with 403
   ``CrossSiteRequest`` unless the origin is in ``HILSTAB_CORS_ORIGINS``. A browser form post
   from another site therefore never writes, even with ``HILSTAB_AUTH_MODE=none``.
3. **Authentication** (``HILSTAB_AUTH_MODE=token``) of ``/api/v1`` from the headers alone,
   before the body is read: an unauthenticated 50 MB body costs nothing. The scope the
   token grants (read, write, admin) is checked against the method (see :mod:`app.api.auth`).
4. **OPTIONS** answers 204 with ``Allow`` listing every method of the path.
5. **Heavy analyses** (POSTs that compute: synthesis, identification, diagnosis...) take
   one of ``HILSTAB_MAX_HEAVY_REQUESTS`` slots; beyond them 503 with ``Retry-After``, so
   light requests stay fast. A heavy request still running after
   ``HILSTAB_MAX_REQUEST_SECONDS`` is answered 503 with ``Retry-After``; a client that
   disconnects, or one answered 503, has its request *cancelled*: the request's
   transaction is rolled back instead of committed (:func:`app.api.deps.get_session`), so
   nothing is stored for an answer nobody receives. The computation itself is *stopped*:
   the request runs under :func:`app.domains.kit.isolate.request_limits` (its cancellation
   event, deadline and memory budget), and each service computes through
   :func:`app.domains.kit.isolate.run`, in a forked worker process that is SIGKILLed when the
   event is set (and that is limited to the memory budget); the slot is free as soon as the
   child is reaped. With ``HILSTAB_ISOLATE=false`` the computation runs in the route's
   thread and, once cancelled, runs to its end there, keeping its slot until then.

Every refusal has the one error shape ``{"error", "detail", "field"}``.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Awaitable, Callable
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import anyio
from starlette.routing import Router
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.config import Settings
from app.domains.kit.isolate import request_limits

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})

#: Last path segments of the POST routes that compute (the heavy analyses).
HEAVY_SUFFIXES = frozenset({
    "frequency-response", "stability", "root-locus", "pd-optimum", "build", "calibrate", "reduce", "identify",
    "compare", "diagnose", "synthesize", "discretize", "design-sweep", "design-model",
})

#: The scope key of the request's cancellation event (set: roll back, do not store).
CANCEL_KEY = "hilstab.cancel"

#: Retry-After (seconds) of a 503 for a full heavy-analysis budget.
BUSY_RETRY_AFTER_S = 5

TokenCheck = Callable[[str, Scope], Awaitable["str | None"]]


def is_heavy(method: str, path: str) -> bool:
    """Whether ``method path`` is a heavy analysis (a computing POST under ``/api/v1``)."""
    return method == "POST" and path.startswith("/api/v1/") and path.rstrip("/").rsplit("/", 1)[-1] in HEAVY_SUFFIXES


def host_name(host: str) -> str:
    """``"Example.org:8000"`` -> ``"example.org"``; ``"[::1]:8000"`` -> ``"::1"``."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    if host.count(":") == 1:
        return host.split(":", 1)[0]
    return host


def host_allowed(host: str, allowed: list[str]) -> bool:
    name = host_name(host)
    for pattern in allowed:
        p = pattern.strip().lower()
        if p == "*" or p == name or (p.startswith("*.") and name.endswith(p[1:])):
            return True
    return False


def _origin_of(scope: Scope, host: str) -> str:
    scheme = scope.get("scheme", "http")
    return f"{scheme}://{host.strip().lower()}"


def _normal_origin(origin: str) -> str:
    parts = urlsplit(origin.strip().lower())
    if not parts.scheme or not parts.netloc:
        return origin.strip().lower()
    port = parts.port
    default = {"http": 80, "https": 443}.get(parts.scheme)
    netloc = parts.hostname or ""
    if ":" in netloc:
        netloc = f"[{netloc}]"
    if port is not None and port != default:
        netloc += f":{port}"
    return f"{parts.scheme}://{netloc}"


def cross_site(scope: Scope, headers: dict[str, str], trusted: list[str]) -> str | None:
    """Why an unsafe request comes from another site (None: it does not, or the origin is trusted)."""
    origin = headers.get("origin")
    fetch_site = headers.get("sec-fetch-site", "").strip().lower()
    trusted_n = {_normal_origin(o) for o in trusted}
    if origin is not None:
        own = _normal_origin(_origin_of(scope, headers.get("host", "")))
        o = _normal_origin(origin)
        if o == own or o in trusted_n:
            return None
        return f"Origin {origin.strip()[:100]!r} is another site"
    if fetch_site == "cross-site":
        return "Sec-Fetch-Site says the request comes from another site"
    return None


def nul_parameter(scope: Scope) -> str | None:
    """The query parameter (or ``"path"``) that holds a NUL character, if any."""
    if "\x00" in scope.get("path", ""):
        return "path"
    raw = scope.get("query_string") or b""
    if b"%00" not in raw and b"\x00" not in raw:
        return None
    for key, value in parse_qsl(raw.decode("latin-1"), keep_blank_values=True):
        if "\x00" in key or "\x00" in value:
            return key.replace("\x00", "") or "query"
    return None


def _leaf_routes(routes: Any) -> Any:
    """The routes with a path pattern and methods (included routers expanded)."""
    for route in routes:
        candidates = getattr(route, "_effective_candidates", None)
        if candidates is not None:  # FastAPI's included router: its routes with the prefix applied
            yield from _leaf_routes(candidates)
        elif getattr(route, "routes", None) and getattr(route, "path_regex", None) is None:
            yield from _leaf_routes(route.routes)
        else:
            yield route


def allowed_methods(router: Router, scope: Scope) -> list[str]:
    """Every method the routes matching ``scope``'s path answer (for ``Allow``)."""
    path = scope.get("path", "")
    methods: set[str] = set()
    for route in _leaf_routes(router.routes):
        regex = getattr(route, "path_regex", None)
        ms = getattr(route, "methods", None)
        if regex is not None and ms and regex.match(path):
            methods.update(ms)
    if methods:
        methods.add("OPTIONS")
        if "GET" in methods:
            methods.add("HEAD")
    order = ["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"]
    return sorted(methods, key=lambda m: order.index(m) if m in order else len(order))


async def send_error(send: Send, status: int, code: str, detail: str, field: str | None = None,
                     headers: dict[str, str] | None = None) -> None:
    """An error answer in the one shape, straight on the ASGI channel."""
    raw = json.dumps({"error": code, "detail": detail, "field": field}).encode()
    hs = [(b"content-type", b"application/json"), (b"content-length", str(len(raw)).encode())]
    hs += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": hs})
    await send({"type": "http.response.body", "body": raw})


class GuardMiddleware:
    """Host, cross-site, authentication, OPTIONS and the heavy budget (module docstring)."""

    def __init__(self, app: ASGIApp, settings: Settings, router: Router, check_token: TokenCheck | None) -> None:
        self.app = app
        self.settings = settings
        self.router = router
        self.check_token = check_token
        self._heavy = 0
        self._lock = threading.Lock()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers") or []}
        method = scope["method"].upper()
        path: str = scope.get("path", "")
        s = self.settings
        if not host_allowed(headers.get("host", ""), s.ALLOWED_HOSTS):
            await send_error(send, 400, "InvalidHost",
                             "the Host header names a host this server does not serve (HILSTAB_ALLOWED_HOSTS)", "Host")
            return
        nul = nul_parameter(scope)
        if nul is not None:
            # PostgreSQL cannot hold or compare a NUL character; SQLite stops strings at it: one answer for both
            await send_error(send, 422, "ValidationError",
                             f"{nul}: a NUL character (%00) is not allowed in a parameter", nul)
            return
        if method in UNSAFE_METHODS:
            why = cross_site(scope, headers, s.CORS_ORIGINS)
            if why is not None:
                await send_error(send, 403, "CrossSiteRequest",
                                 f"{why}: a {method} from another site is refused (HILSTAB_CORS_ORIGINS lists the "
                                 "sites that may write)", "Origin")
                return
        if method == "OPTIONS" and "access-control-request-method" not in headers:
            allow = allowed_methods(self.router, scope)
            if not allow:
                await send_error(send, 404, "NotFound", "no such path")
                return
            await send({"type": "http.response.start", "status": 204,
                        "headers": [(b"allow", ", ".join(allow).encode())]})
            await send({"type": "http.response.body", "body": b""})
            return
        if path.startswith("/api/v1/") and self.check_token is not None and s.AUTH_MODE == "token":
            refusal = await self.check_token(method, scope)
            if refusal is not None:
                status = 403 if refusal.startswith("scope:") else 401
                detail = refusal.removeprefix("scope:")
                await send_error(send, status, "Forbidden" if status == 403 else "Unauthorized", detail,
                                 "Authorization", {"WWW-Authenticate": "Bearer"} if status == 401 else None)
                return
        if not is_heavy(method, path):
            await self.app(scope, receive, send)
            return
        with self._lock:
            if self._heavy >= s.MAX_HEAVY_REQUESTS:
                busy = True
            else:
                busy = False
                self._heavy += 1
        if busy:
            await send_error(send, 503, "ServiceBusy",
                             f"{s.MAX_HEAVY_REQUESTS} heavy analyses are running (HILSTAB_MAX_HEAVY_REQUESTS); retry "
                             "later or submit it as a job (POST /api/v1/jobs)", None,
                             {"Retry-After": str(BUSY_RETRY_AFTER_S)})
            return
        try:
            await self._heavy_call(scope, receive, send)
        finally:
            with self._lock:
                self._heavy -= 1

    async def _heavy_call(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Run a heavy request under the wall-clock limit, cancelling it on disconnect or time-out."""
        cancel = threading.Event()
        scope[CANCEL_KEY] = cancel
        body_done = anyio.Event()
        finished = anyio.Event()
        limit = self.settings.MAX_REQUEST_SECONDS

        async def guarded_receive() -> Message:
            message = await receive()
            if message["type"] == "http.request" and not message.get("more_body", False):
                body_done.set()
            elif message["type"] == "http.disconnect":
                cancel.set()
                body_done.set()
            return message

        responded = False

        async def guarded_send(message: Message) -> None:
            nonlocal responded
            if cancel.is_set():
                return  # answered already (time-out) or nobody listens: drop
            if message["type"] == "http.response.body" and not message.get("more_body", False):
                responded = True  # a disconnect from now on is the normal end, not a cancellation
            await send(message)

        async def run_app() -> None:
            try:
                await self.app(scope, guarded_receive, guarded_send)
            finally:
                finished.set()

        async def watch_disconnect() -> None:
            await body_done.wait()
            while not finished.is_set() and not cancel.is_set() and not responded:
                message = await receive()
                if message["type"] == "http.disconnect":
                    if not responded:
                        cancel.set()
                    return

        # the limits reach the route's thread (a context variable) and its isolate.run (a worker process)
        with request_limits(cancel, limit, self.settings.MAX_REQUEST_MEMORY_MB, self.settings.ISOLATE,
                            self.settings.BLAS_THREADS):
            async with anyio.create_task_group() as tg:
                tg.start_soon(run_app)
                tg.start_soon(watch_disconnect)
                with anyio.move_on_after(limit):
                    await finished.wait()
                if not finished.is_set() and not cancel.is_set():
                    cancel.set()
                    await send_error(
                        send, 503, "RequestTimeout",
                        f"the analysis ran past the limit of {limit:g} s (HILSTAB_MAX_REQUEST_SECONDS); nothing was "
                        "stored; submit it as a job (POST /api/v1/jobs) or reduce its size", None,
                        {"Retry-After": str(max(1, int(limit)))},
                    )
                await finished.wait()
                tg.cancel_scope.cancel()


def heavy_in_flight(app: Any) -> int:
    """Heavy analyses running now (for tests and health)."""
    guard = getattr(app.state, "guard", None)
    return 0 if guard is None else guard._heavy

