"""Finished tasks of a run as JSON lines, so that `--resume` continues where a run stopped.

A file starts with a header line, ``{"header": {...}}``: the run's settings that change its
results. Each further line is one finished task, ``{"key": [setting, kind, index, seed],
"result": {...}}``, written and flushed as the task finishes.
"""

from __future__ import annotations

import hashlib
import json
import os

from tpgp.report import jsonable

from .base import ReshelvingError


def normalised(x):
    """`x` as it reads back from JSON (tuples as lists, numpy as plain Python)."""
    return json.loads(json.dumps(jsonable(x)))


def file_digest(*paths) -> str:
    """sha256 over the bytes of `paths`, in order (a saved skill is its .pt and its settings file)."""
    h = hashlib.sha256()
    for path in paths:
        with open(path, "rb") as f:
            h.update(f.read())
    return h.hexdigest()


class ResultLog:
    """A JSON-lines file of finished tasks (see the module docstring).

    path: the file. header: the settings of this run (JSON-able).
    resume: read the finished tasks of an earlier run with the same header and append to it;
        otherwise the file is started anew. A header that differs raises `ReshelvingError`.
    """

    def __init__(self, path, header: dict, resume: bool = False):
        self.path = str(path)
        self.header = normalised(header)
        self.done: dict = {}
        if resume and os.path.exists(self.path):
            self._read()
        else:
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            with open(self.path, "w") as f:
                f.write(json.dumps({"header": self.header}) + "\n")

    def _read(self) -> None:
        with open(self.path) as f:
            text = f.read()
        if text and not text.endswith("\n"):  # stopped while writing a line: the next one starts afresh
            with open(self.path, "a") as f:
                f.write("\n")
        lines = text.splitlines()
        try:
            header = json.loads(lines[0])["header"] if lines else None
        except (json.JSONDecodeError, KeyError, TypeError):
            header = None
        if not isinstance(header, dict):
            raise ReshelvingError(f"{self.path} has no header line; it was not written by tpgp reshelve: "
                                  "run without --resume or choose another --out")
        if header != self.header:
            keys = sorted(set(header) | set(self.header))
            diff = [f"{k}: {header.get(k, '(unset)')!r} there, {self.header.get(k, '(unset)')!r} now"
                    for k in keys if header.get(k) != self.header.get(k)]
            raise ReshelvingError(f"--resume: {self.path} was written with other settings ({'; '.join(diff)}); "
                                  "resume with the same settings, or run without --resume or with another --out")
        for line in lines[1:]:
            try:
                entry = json.loads(line)
                self.done[tuple(entry["key"])] = entry["result"]
            except (json.JSONDecodeError, KeyError, TypeError):
                continue  # a line cut short when the run was stopped: that task runs again

    def add(self, key: tuple, result: dict) -> dict:
        """Append one finished task and return its result as it reads back from the file."""
        result = normalised(result)
        key = tuple(normalised(list(key)))
        with open(self.path, "a") as f:
            f.write(json.dumps({"key": list(key), "result": result}) + "\n")
        self.done[key] = result
        return result
