"""The zero-shot stage's typed errors (the CLI prints them as one line and exits 2)."""

from __future__ import annotations

from trajprep.errors import TrajprepError


class ZeroShotError(TrajprepError):
    """A zero-shot input or output is not what the protocol needs (the message names it)."""


class EndpointError(ZeroShotError):
    """The endpoint cannot serve this run (refused, unreachable, out of quota): the run stops."""

    status: int | None = None   # the HTTP status of a refused request, when there was one
