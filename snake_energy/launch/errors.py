"""The launcher's one error: an impossible input or a failed start, said in one line."""

from __future__ import annotations


class LaunchError(RuntimeError):
    """A swim that cannot start as asked; the text is one line for the user."""
