"""ASGI middlewares: infrastructure faults, body size limit, the pre-body gate, security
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
    body = json.dumps(
        {"detail": f"request body larger than the limit of {max_bytes / 1e6:.0f} MB; "
                   "gzip the CSV (.csv.gz)"}
    ).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


class GateMiddleware:
    """Decide what may be refused before a single byte of the body is read.

    ``gate(method, path, query, headers, client)`` runs in a worker thread (it queries the
    database) and returns None to let the request through or ``(status, detail, headers)``
    to answer at once: an upload without a valid token, over its rate limit or over the
    split's quota (``?split=`` in the URL), or a request without a token over its client
    address's budget.
    """

    def __init__(self, app, gate, anon_gate) -> None:
        self.app, self.gate, self.anon_gate = app, gate, anon_gate

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        import anyio

        client = (scope.get("client") or ("", 0))[0]
        args = (scope["method"], scope.get("path", ""),
                scope.get("query_string", b"").decode("latin-1"), scope.get("headers", []),
                client)
        verdict = self.anon_gate(*args)  # no I/O: on the event loop
        if verdict == "upload":  # database queries: in a worker thread
            verdict = await anyio.to_thread.run_sync(self.gate, *args)
        if verdict is None:
            return await self.app(scope, receive, send)
        status, detail, extra = verdict
        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"),
                   (b"content-length", str(len(body)).encode()), (b"connection", b"close")]
        headers += [(k.lower().encode(), str(v).encode()) for k, v in (extra or {}).items()]
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})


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
