"""The console's access token, as Jupyter's: a random token printed at start in the URL
(`http://HOST:PORT/?token=...`), asked for on every route as the `token` query parameter or an
`Authorization: Bearer` header; anything else gets 401. A read-only token may look but not
command (403). Tokens are compared in constant time."""

from __future__ import annotations

import hmac
import secrets
from collections.abc import Mapping

TOKEN_BYTES = 32
"""Random bytes of a token (256 bits; 43 URL-safe characters)."""


class Access:
    """One token and what it may do."""

    def __init__(self, read_only: bool = False, token: str | None = None) -> None:
        self.token = token or secrets.token_urlsafe(TOKEN_BYTES)
        self.read_only = read_only

    def given(self, query: Mapping[str, str], headers: Mapping[str, str]) -> str | None:
        """The token a request carries (query first, then the Bearer header), or None."""
        if "token" in query:
            return query["token"]
        scheme, _, value = headers.get("Authorization", "").partition(" ")
        return value.strip() if scheme.lower() == "bearer" else None

    def allows(self, query: Mapping[str, str], headers: Mapping[str, str]) -> bool:
        """Whether the request carries the token (constant-time comparison)."""
        given = self.given(query, headers)
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    @property
    def can_command(self) -> bool:
        return not self.read_only
