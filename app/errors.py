"""What a service refuses, said in the domain's terms: no HTTP status, no header.

The services (``app.*.service``) raise these; the HTTP edge maps them to problem documents in one
place (``app.problems.domain_problem``, registered by ``app.main``) and the CLI prints their
``detail`` (``app.cli.service_commands``). ``detail`` is the sentence both show.
"""

from __future__ import annotations

from typing import Any


class DomainError(Exception):
    """A refusal of a service; ``detail`` says why, for whoever asked."""

    def __init__(self, detail: str):
        super().__init__(detail)
        self.detail = detail


class NotFound(DomainError):
    """The thing asked for does not exist, or is not the caller's to know of."""


class Conflict(DomainError):
    """The request contradicts what is stored (another body under the same id, a state that forbids it)."""


class Invalid(DomainError):
    """One field of the request cannot be used.

    ``field`` is its JSON path (``$`` the whole document), ``message`` what is wrong with it, and
    ``context`` more about it, in order (e.g. the observer's ``gamma``).
    """

    def __init__(self, detail: str, *, field: str, message: str, **context: Any):
        super().__init__(detail)
        self.field, self.message, self.context = field, message, context

    def field_errors(self) -> list[dict[str, Any]]:
        return [{"path": self.field, "message": self.message, **self.context}]


class Unavailable(DomainError):
    """Not now, through no fault of the request: the same request may succeed after ``retry_after_s``."""

    def __init__(self, detail: str, *, retry_after_s: int):
        super().__init__(detail)
        self.retry_after_s = retry_after_s
