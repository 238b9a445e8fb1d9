"""What every request passes before any route sees it (pure ASGI middleware):

- :class:`RequestGuard`: the ``Host`` header must be one this server answers to (so a page
  whose DNS name was rebound to this machine reads nothing), and a request that changes
  something, or opens a websocket, must come from this server's own pages: its
  ``Origin`` (or, without one, its ``Referer``) is this server's origin, or it carries a
  credential or header no other site's page can make a browser add (``Authorization``,
  ``X-Requested-With``, which a cross-site page could only send after a CORS pre-flight
  this server never grants). 403 otherwise.
- :class:`PageLogin`: the dashboard's pages need the session cookie; without it they
  redirect to the login page, and ``?token=...`` (the link printed at start-up) logs in and
  redirects to the same page without it.
"""

from __future__ import annotations

import ipaddress
import socket
from urllib.parse import parse_qsl, quote, urlencode, urlsplit

from starlette.datastructures import Headers, MutableHeaders
from starlette.responses import JSONResponse, RedirectResponse
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocketClose

from app.services.auth import SESSION_COOKIE, TokenRegistry
from app.settings import Settings

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
# Sent by the dashboard's own fetches (common.js): a simple cross-site form or fetch
# cannot add it.
DASHBOARD_HEADER = "x-requested-with"
LOGIN_PAGE = "/ui/login.html"
SESSION_MAX_AGE_S = 30 * 24 * 3600
WILDCARD_ADDRESSES = frozenset({"0.0.0.0", "::", ""})


def host_name(host_header: str) -> str:
    """The name part of a Host header: ``[::1]:8000`` -> ``::1``, ``lab:80`` -> ``lab``."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else ""
    name, _, port = host.rpartition(":")
    return name if name and port.isdigit() else host


def _is_ip_literal(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


class HostAllowList:
    """The names this server answers to: the address it is bound to, localhost and the
    loopback addresses, and ``settings.allowed_hosts``. Bound to every interface, it also
    answers to this machine's own names and to any IP address (a rebinding attack always
    comes with a DNS name of the attacker's, never with an address)."""

    def __init__(self, settings: Settings) -> None:
        bound = settings.host.strip("[]").lower()
        names = {"localhost", "127.0.0.1", "::1", bound,
                 *(h.strip("[]").lower() if _is_ip_literal(h.strip("[]")) else host_name(h)
                   for h in settings.allowed_hosts)}
        self.any = "*" in settings.allowed_hosts
        self.every_interface = bound in WILDCARD_ADDRESSES
        if self.every_interface:
            names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
        self.names = frozenset(names)

    def allows(self, host_header: str) -> bool:
        name = host_name(host_header)
        if not name:
            return False
        if self.any or name in self.names:
            return True
        return self.every_interface and _is_ip_literal(name)


def _origin_of(url: str) -> str | None:
    parts = urlsplit(url)
    if not parts.scheme or not parts.netloc:
        return None
    return f"{parts.scheme}://{parts.netloc}".lower()


class RequestGuard:
    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.hosts = HostAllowList(settings)
        self.extra_origins = frozenset(settings.allowed_origins)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        host = headers.get("host", "")
        problem = None
        if not self.hosts.allows(host):
            problem = (f"this server does not answer to the host {host_name(host)!r}; add it "
                       f"to allowed_hosts (--allowed-host, REPRDICE_ALLOWED_HOSTS)")
        elif scope["type"] == "websocket" or scope["method"] in UNSAFE_METHODS:
            problem = self._cross_site(scope, headers, host)
        if problem is None:
            await self.app(scope, receive, _with_frame_headers(send) if scope["type"] == "http"
                           else send)
        elif scope["type"] == "websocket":
            await WebSocketClose(code=1008, reason=problem[:120])(scope, receive, send)
        else:
            await JSONResponse({"detail": problem}, status_code=403)(scope, receive, send)

    def _cross_site(self, scope: Scope, headers: Headers, host: str) -> str | None:
        """Why the request may come from another site's page, or None."""
        secure = scope.get("scheme") in ("https", "wss")
        own = f"{'https' if secure else 'http'}://{host}".lower()
        origin = headers.get("origin")
        if origin is None and "referer" in headers:
            origin = _origin_of(headers["referer"]) or "null"
        if origin is not None:
            origin = origin.lower()
            if origin == own or origin in self.extra_origins:
                return None
            return (f"a request from {origin} may not change anything here; only pages of "
                    f"{own} (or allowed_origins) may")
        if scope["type"] == "http" and ("authorization" in headers
                                        or DASHBOARD_HEADER in headers):
            return None
        return ("a request that changes something needs an Origin of this server, an "
                "Authorization header, or the dashboard's X-Requested-With header")


def _with_frame_headers(send: Send) -> Send:
    """No other site may frame these pages (clickjacking a Cancel button); the dashboard
    frames its own inspector."""
    async def send_with_headers(message: dict) -> None:
        if message["type"] == "http.response.start":
            headers = MutableHeaders(scope=message)
            headers.setdefault("X-Frame-Options", "SAMEORIGIN")
            headers.setdefault("X-Content-Type-Options", "nosniff")
        await send(message)
    return send_with_headers


def _is_page(path: str) -> bool:
    return path == "/" or (path.startswith("/ui/") and (path.endswith(".html")
                                                        or path.endswith("/")))


class PageLogin:
    def __init__(self, app: ASGIApp, registry: TokenRegistry) -> None:
        self.app = app
        self.registry = registry

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if (scope["type"] != "http" or scope["method"] not in ("GET", "HEAD")
                or path.startswith("/api/") or not self.registry.enabled):
            await self.app(scope, receive, send)
            return
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"),
                          keep_blank_values=True)
        given = [value for key, value in query if key == "token"]
        if given:
            rest = urlencode([(key, value) for key, value in query if key != "token"])
            target = path + (f"?{rest}" if rest else "")
            if self.registry.lookup(given[-1]) is not None:
                response = RedirectResponse(target, status_code=303)
                set_session_cookie(response, given[-1], secure=scope.get("scheme") == "https")
            else:  # a stale link: the login page says so
                response = RedirectResponse(f"{_login_for(target)}&refused=1", status_code=303)
            response.headers["Referrer-Policy"] = "no-referrer"
            await response(scope, receive, send)
            return
        if _is_page(path) and path != LOGIN_PAGE:
            cookie = _cookie(Headers(scope=scope), SESSION_COOKIE)
            if self.registry.lookup(cookie) is None:
                raw_query = scope.get("query_string", b"").decode("latin-1")
                target = path + (f"?{raw_query}" if raw_query else "")
                await RedirectResponse(_login_for(target), status_code=303)(scope, receive, send)
                return
        await self.app(scope, receive, send)


def _login_for(target: str) -> str:
    """The login page, which returns to ``target`` once logged in."""
    return f"{LOGIN_PAGE}?next={quote(target, safe='')}"


def _cookie(headers: Headers, name: str) -> str | None:
    for part in headers.get("cookie", "").split(";"):
        key, _, value = part.strip().partition("=")
        if key == name:
            return value
    return None


def set_session_cookie(response, token: str, *, secure: bool) -> None:
    """The login cookie: the browser sends it back only to this server, only from its own
    pages (SameSite=Strict), and no script can read it (HttpOnly)."""
    response.set_cookie(SESSION_COOKIE, token, max_age=SESSION_MAX_AGE_S, httponly=True,
                        samesite="strict", secure=secure, path="/")
