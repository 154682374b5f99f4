"""Errors the tracker raises: a bad selection (user-fixable) and a cancel."""

from __future__ import annotations

from ..errors import CommandError


class TrackError(CommandError):
    """The rope selection or the init frame cannot be used.

    The message says what is wrong and what to do (unknown name, empty box,
    init frame out of range, fewer than 3 usable rope markers, unsure
    automatic detection). The CLI prints it as one line on stderr.
    """


class Cancelled(Exception):
    """`progress(fraction)` returned False: the caller asked the tracker to stop."""
