"""Who a request comes from: the users and their tokens (from the settings and the token
file, or one token made at start-up when none is configured), looked up in constant time.

A token grants what its role says: ``write`` everything a user can do from the dashboard,
``read`` looking at everything (runs, curves, logs, artifacts, the inspector) and changing
nothing. With authentication switched off (loopback only) every request is the local user.
"""

from __future__ import annotations

import getpass
import secrets
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from app.settings import Settings, TokenEntry, parse_token_entries

# The HttpOnly cookie the browser's login sets; it holds the token itself, so a token
# removed from the configuration logs its browsers out at the next restart.
SESSION_COOKIE = "reprdice_token"


@dataclass(frozen=True)
class Principal:
    """The user a request acts as."""

    name: str
    can_write: bool


class TokenRegistry:
    def __init__(self, entries: list[TokenEntry], *, enabled: bool = True,
                 generated: str | None = None) -> None:
        self.enabled = enabled
        self.generated = generated
        """The token made at start-up (none was configured), for the start-up line."""
        self._entries = [(entry.token.get_secret_value().encode(),
                          Principal(entry.name, entry.role == "write")) for entry in entries]
        self._local = Principal(_local_user(), can_write=True)

    @classmethod
    def from_settings(cls, settings: Settings) -> "TokenRegistry":
        """The configured tokens; with none, one made now for the local user."""
        if not settings.auth:
            return cls([], enabled=False)
        entries = list(settings.tokens)
        if settings.token_file is not None:
            entries += read_token_file(settings.token_file)
        if entries:
            names = [entry.name for entry in entries]
            tokens = [entry.token.get_secret_value() for entry in entries]
            if len(set(tokens)) != len(tokens):
                raise ValueError("tokens: two users share a token; give each its own")
            if len(set(names)) != len(names):
                raise ValueError("tokens: a user name appears twice")
            return cls(entries)
        token = secrets.token_urlsafe(32)
        return cls([TokenEntry(name=_local_user(), token=token)], generated=token)

    def lookup(self, token: str | None) -> Principal | None:
        """The user whose token this is, or None. Every entry is compared, each in
        constant time, so the answer's timing says nothing about which one matched."""
        if not self.enabled:
            return self._local
        if not token:
            return None
        given = token.encode()
        found = None
        for known, principal in self._entries:
            if secrets.compare_digest(known, given):
                found = principal
        return found


def read_token_file(path: Path) -> list[TokenEntry]:
    try:
        text = path.read_text()
    except OSError as error:
        raise ValueError(f"token_file {path}: {error.strerror}") from None
    try:
        return [TokenEntry(**entry) for entry in parse_token_entries(text)]
    except ValueError as error:
        if not isinstance(error, ValidationError):
            raise ValueError(f"token_file {path}: {error}") from None
        first = error.errors()[0]  # its message, never its input: that is a token
        raise ValueError(f"token_file {path}: {'.'.join(map(str, first['loc']))}: "
                         f"{first['msg']}") from None


def _local_user() -> str:
    try:
        name = getpass.getuser()
    except (KeyError, OSError):
        return "local"
    # The name must fit a token entry's pattern; odd login names become "local".
    return name if name.replace("_", "").replace("-", "").replace(".", "").isalnum() else "local"
