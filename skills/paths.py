"""File-system checks shared by the commands and the libraries that write files."""

from __future__ import annotations

import os

__all__ = ["unwritable_reason"]


def unwritable_reason(folder: str) -> str | None:
    """Why nothing can be created in ``folder`` (or in the folders it would be made in), or None.

    Walks up to the nearest folder that exists: a file there, or a folder without write access,
    is the reason.
    """
    parent = os.path.abspath(folder)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        return f"{parent} is a file, so nothing can be written below it"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"the folder {parent} cannot be written"
    return None
