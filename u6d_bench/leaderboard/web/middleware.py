"""ASGI middlewares: infrastructure faults (outermost), the gate in front of every route
(body size, authentication, rate and quota before the body), the body counter, security
headers."""

from __future__ import annotations

import json
import logging

log = logging.getLogger("u6d_bench.leaderboard.web")


class FaultMiddleware:
    """The one layer that turns infrastructure faults into answers a client can act on.

    Whatever raises it (a route, a dependency, the gate, another middleware), an
    exception that :func:`u6d_bench.leaderboard.faults.classify` recognises (a pool
    timeout, the database down, restarting or locked, a full disk) answers HTTP 503 (507
    for a full disk) with ``Retry-After`` instead of a 500. Added last, so that it wraps
    every other middleware.
    """

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        from u6d_bench.leaderboard.faults import classify

        started = False

        async def tracking_send(msg):
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as e:
            fault = classify(e)
            if fault is None or started:
                raise
            log.warning("%s %s: %s (%s: %s)", scope.get("method"), scope.get("path"),
                        fault.detail, type(e).__name__, str(e).splitlines()[0][:300]
                        if str(e) else "")
            body = json.dumps({"detail": fault.detail}).encode()
            await send({"type": "http.response.start", "status": fault.status, "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"retry-after", str(fault.retry_after_s).encode()),
                (b"cache-control", b"no-store"), *SecurityHeadersMiddleware.HEADERS]})
            await send({"type": "http.response.body", "body": body})


class BodyTooLarge(Exception):
    pass


class BodyLimitMiddleware:
    """Refuse request bodies over the limit without reading them (HTTP 413)."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                try:
                    n = int(v)
                except ValueError:
                    n = -1
                if n < 0 or n > self.max_bytes:
                    return await _too_large(send, self.max_bytes)
        seen = 0
        exceeded = False
        replaced = False

        async def counting_receive():
            nonlocal seen, exceeded
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    exceeded = True
                    raise BodyTooLarge()
            return msg

        async def guarded_send(msg):
            # FastAPI turns errors while reading a body into its own 400: whatever the app
            # answers after the limit was hit becomes our 413
            nonlocal replaced
            if replaced:
                return
            if exceeded and msg["type"] == "http.response.start":
                replaced = True
                await _too_large(send, self.max_bytes)
                return
            await send(msg)

        try:
            await self.app(scope, counting_receive, guarded_send)
        except BodyTooLarge:
            if not replaced:
                await _too_large(send, self.max_bytes)


async def _too_large(send, max_bytes):
    if max_bytes >= 1 << 20:
        what = f"{max_bytes / 1e6:.0f} MB; gzip the CSV (.csv.gz)"
    else:
        what = f"{max_bytes / 1024:.0f} KB of this route"
    body = json.dumps({"detail": f"request body larger than the limit of {what}"}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


def content_length(scope) -> int | None:
    """The request's Content-Length (None: absent, -1: not a number)."""
    for k, v in scope.get("headers", []):
        if k == b"content-length":
            try:
                return int(v)
            except ValueError:
                return -1
    return None


async def answer(send, status: int, detail: str, extra: dict | None = None) -> None:
    """A JSON error answer that closes the connection (the body was not read)."""
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"),
               (b"content-length", str(len(body)).encode()), (b"connection", b"close")]
    headers += [(k.lower().encode(), str(v).encode()) for k, v in (extra or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def leaf_routes(router, prefix: str = "") -> list[tuple[frozenset, str]]:
    """``[(methods, path template)]`` of every route under ``router``, included routers
    walked (FastAPI keeps them nested), mounts left out (they serve static files)."""
    out = []
    for route in router.routes:
        inner = getattr(route, "original_router", None)
        if inner is not None:  # an included router
            ctx = getattr(route, "include_context", None)
            out += leaf_routes(inner, prefix + getattr(ctx, "prefix", ""))
        elif hasattr(route, "routes") and not hasattr(route, "methods"):
            continue  # a Mount
        elif getattr(route, "path", None) is not None:
            out.append((frozenset(getattr(route, "methods", None) or ()),
                        prefix + route.path))
    return out


class GateMiddleware:
    """The one gate in front of every route: body size, then authentication, then rate
    limit and quota, all decided before a single byte of the body is read.

    ``policy_of(method, route_path)`` names what a route needs (``route_path`` is the
    template of the route the request matches in ``router``, e.g.
    ``/api/v1/submissions/{sub_id}``, or None); ``max_body(policy)`` its body limit in
    bytes. ``check(policy, method, path, query, headers, client)`` returns None to let
    the request through or ``(status, detail, headers)`` to answer at once; it runs on
    the event loop when ``needs_io(policy, headers)`` is False, else in a worker thread
    (it queries the database). A request let through has its body counted as it is
    read: past the limit it is answered 413 (chunked bodies without a Content-Length
    included).
    """

    def __init__(self, app, router, policy_of, max_body, check, needs_io) -> None:
        self.app, self.router = app, router
        self.policy_of, self.max_body, self.check, self.needs_io = (policy_of, max_body,
                                                                     check, needs_io)
        self._table: list | None = None

    def route_path(self, scope) -> str | None:
        """The template of the route ``scope`` goes to (None: no route takes it)."""
        if self._table is None:  # the routes are all included by the first request
            from starlette.routing import compile_path

            self._table = [(compile_path(path)[0], methods, path)
                           for methods, path in leaf_routes(self.router)]
        path, method = scope.get("path", ""), scope["method"]
        for regex, methods, template in self._table:
            if (not methods or method in methods) and regex.match(path):
                return template
        return None

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        import anyio

        method = scope["method"]
        policy = self.policy_of(method, self.route_path(scope))
        limit = self.max_body(policy)
        n = content_length(scope)
        if n is not None and (n < 0 or n > limit):
            return await _too_large(send, limit)
        headers = scope.get("headers", [])
        client = (scope.get("client") or ("", 0))[0]
        args = (policy, method, scope.get("path", ""),
                scope.get("query_string", b"").decode("latin-1"), headers, client)
        if self.needs_io(policy, headers):  # database queries: in a worker thread
            verdict = await anyio.to_thread.run_sync(self.check, *args)
        else:
            verdict = self.check(*args)
        if verdict is not None:
            status, detail, extra = verdict
            return await answer(send, status, detail, extra)
        scope["u6d.gated"] = policy  # the routes see that the gate spent the rate limit
        await BodyLimitMiddleware(self.app, limit)(scope, receive, send)


class SecurityHeadersMiddleware:
    """Headers that keep pages from being framed, sniffed or running injected script."""

    HEADERS = [
        (b"x-content-type-options", b"nosniff"),
        (b"x-frame-options", b"DENY"),
        (b"referrer-policy", b"same-origin"),
    ]
    CSP_HTML = (b"default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
                b"frame-ancestors 'none'; form-action 'self'; base-uri 'none'")
    CSP_OTHER = b"default-src 'none'; style-src 'unsafe-inline'; frame-ancestors 'none'"

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_headers(msg):
            if msg["type"] == "http.response.start":
                headers = list(msg.get("headers", []))
                ctype = next((v for k, v in headers if k == b"content-type"), b"")
                if ctype.startswith(b"text/html"):
                    headers.append((b"content-security-policy", self.CSP_HTML))
                else:
                    headers.append((b"content-security-policy", self.CSP_OTHER))
                headers.extend(self.HEADERS)
                msg = dict(msg, headers=headers)
            await send(msg)

        await self.app(scope, receive, send_with_headers)
