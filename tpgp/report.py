"""JSON reports written by the tpgp commands."""

from __future__ import annotations

import json
import os

import numpy as np


def jsonable(x):
    """`x` with numpy arrays and scalars turned into plain Python; keys starting with '_' dropped."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def write_json(path, report: dict) -> str:
    """Write `report` to `path` (folders created), return the path."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(jsonable(report), f, indent=2)
    return str(path)
