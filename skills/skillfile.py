"""The on-disk format of a trained TPGP (``TPGP.save`` / ``TPGP.load``), version 4: a `safetensors`
file, its tensors the skill's plain tensors and its metadata one JSON header (``"tpgp"``). Neither
holds code: reading one parses a length, a JSON text and raw little-endian numbers, never a pickle.

Tensors (M frames, d-D positions, D = K = d + 1; U, V inducing points; N training states):

===================================  =============  =========================================
name                                 shape          meaning
===================================  =============  =========================================
``policy.{x_mean,x_scale}``          (M, D)         input normalisation of each local policy
``policy.{y_mean,y_scale}``          (M, K)         output normalisation
``policy.Z``                         (M, K, U, D)   inducing points
``policy.lengthscale``               (M, K, D)      Matern-5/2 ARD lengthscales
``policy.{outputscale,noise}``       (M, K)         output scales, likelihood noise
``policy.a``, ``policy.B``           (M, K, U), (M, K, U, U)   whitened posterior (eq. 10)
``relevance.Z``                      (M, V, 1)      the relevance GP's inducing progress values
``relevance.{lengthscale,a}``        (M, 1), (M, V)
``relevance.outputscale``            (M,)
``train_states.{m}``                 (N, D)         frame m's training states (for the extras)
``train_extras``                     (N, k)         the extras of those states
===================================  =============  =========================================

The header holds ``format`` (``"tpgp.skill"``), ``version``, the options (``config``) and the
scalars of the fit (keypoints, delay, bridges, scores, timings). `load_parts` checks every entry
against the others before a skill is built from them: a file that passes rolls out.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import torch

from .checks import describe
from .errors import SkillError, SkillFileError
from .npz import file_path

FORMAT = "tpgp.skill"
FORMAT_VERSION = 4
HEADER_KEY = "tpgp"
MAX_FRAMES = 64
_AGAIN = "train the skill again from its demonstrations and save it"


def write_skill_file(path, meta_text: str, tensors: dict) -> None:
    """Write `tensors` ({name: tensor}) and the JSON text `meta_text` as a safetensors file."""
    from safetensors.torch import save_file

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    save_file({k: v.detach().contiguous().clone() for k, v in tensors.items()}, str(path),
              metadata={HEADER_KEY: meta_text})


def read_skill_file(path) -> tuple[dict, dict]:
    """The header (a dict) and the tensors ({name: tensor}) of a skill file, unchecked beyond
    their syntax; a file that is not one is a `SkillFileError`."""
    path = file_path(path, "skill file")
    if not os.path.isfile(path):
        raise SkillFileError(f"skill file {path} does not exist" if not os.path.exists(path) else
                             f"skill file {path} is not a file; pass the file TPGP.save wrote")
    try:
        with open(path, "rb") as f:
            head = f.read(9)
    except OSError as e:
        raise SkillFileError(f"skill file {path} could not be opened ({e.strerror or e})") from None
    # safetensors: an 8-byte header length, then the JSON header (whose length may start with 0x80)
    if head[8:9] != b"{" and (head.startswith(b"PK\x03\x04") or head[:1] == b"\x80"):
        # a zip archive or a pickle: what torch.save wrote for format versions 1 and 2
        raise SkillFileError(f"{path} is a torch archive (skill format version 2 or earlier); this tpgp reads version "
                             f"{FORMAT_VERSION} (safetensors), which holds no pickle: {_AGAIN}")
    from safetensors import safe_open

    try:
        with safe_open(path, framework="pt") as f:
            header = (f.metadata() or {}).get(HEADER_KEY)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # noqa: BLE001 - safetensors raises its own error types for a malformed file
        raise SkillFileError(f"{path} could not be read as a tpgp skill ({_reason(e)}); it is not a file TPGP.save "
                             "wrote, or it is damaged") from None
    except BaseException as e:
        if type(e).__name__ != "PanicException":   # a panic of the Rust reader: still a malformed file
            raise
        raise SkillFileError(f"{path} could not be read as a tpgp skill ({_reason(e)}); it is damaged") from None
    if header is None:
        raise SkillFileError(f"{path} is a safetensors file without a tpgp header; it is not a skill TPGP.save wrote")
    try:
        meta = json.loads(header)
    except (ValueError, RecursionError) as e:
        raise SkillFileError(f"{path} has a header that is not valid JSON ({_reason(e)}); the file is damaged") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise SkillFileError(f"{path} is not a tpgp skill file (format {found!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise SkillFileError(f"{path} has skill format version {meta.get('version')!r}; this tpgp reads version "
                             f"{FORMAT_VERSION}: {_AGAIN}")
    return meta, tensors


# ------------------------------------------------------------------------------------------ checks
class _Bad(Exception):
    """One malformed entry (turned into a SkillFileError that names the file)."""


def _whole(meta, key, low, high):
    v = meta[key]
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise _Bad(f"'{key}' = {v!r}; expected a whole number in [{low}, {high}]")
    return v


def _real(v, what, low=-math.inf, high=math.inf):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _Bad(f"{what} is {describe(v)}; expected a number")
    x = float(v)
    if not (math.isfinite(x) and low <= x <= high):
        raise _Bad(f"{what} = {v!r}; expected a finite number in [{low}, {high}]")
    return x


def _reals(v, what, shape):
    try:
        arr = np.asarray(v)
    except (ValueError, TypeError, OverflowError, RecursionError):
        arr = None
    if arr is None or arr.dtype.kind not in "iuf" or arr.shape != shape:
        raise _Bad(f"{what} is {describe(v)}; expected {shape} numbers")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise _Bad(f"{what} holds NaN or inf")
    return arr


def _tensor(tensors, key, shape, positive=False, nonnegative=False):
    """Tensor `key` as float64 of `shape` (None: any size on that axis), finite."""
    if key not in tensors:
        raise KeyError(key)
    t = tensors[key]
    if not t.is_floating_point():
        raise _Bad(f"tensor '{key}' has dtype {t.dtype}; expected floating point")
    if t.dim() != len(shape) or any(s is not None and s != n for s, n in zip(shape, t.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise _Bad(f"tensor '{key}' has shape {tuple(t.shape)}; expected {want}")
    t = t.to(torch.float64)
    if not bool(torch.isfinite(t).all()):
        raise _Bad(f"tensor '{key}' holds NaN or inf")
    if positive and not bool((t > 0).all()):
        raise _Bad(f"tensor '{key}' holds values <= 0; its entries are scales")
    if nonnegative and not bool((t >= 0).all()):
        raise _Bad(f"tensor '{key}' holds negative values; its entries are variances")
    return t


def check_parts(meta: dict, tensors: dict) -> dict:
    """Every entry of a version-4 skill file checked against the others; returns the values a skill
    is built from ({"dim", "n_frames", ..., "tensors": {name: float64 tensor}}). Raises KeyError
    for a missing entry and _Bad for a malformed one."""
    from .transit import TransitBridge

    d = _whole(meta, "dim", 2, 3)
    M = _whole(meta, "n_frames", 1, MAX_FRAMES)
    D = d + 1
    out = {"dim": d, "n_frames": M, "mean_steps": _real(meta["mean_steps"], "'mean_steps'", 1.0, 1e6)}
    names, widths = meta["extra_names"], meta["extra_widths"]
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names) and len(set(names)) == len(names)):
        raise _Bad(f"'extra_names' = {names!r}; expected a list of distinct texts")
    if not (isinstance(widths, list) and len(widths) == len(names)
            and all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 10**6 for w in widths)):
        raise _Bad(f"'extra_widths' = {widths!r}; expected one whole number >= 1 per extra name")
    out["extra_names"], out["extra_widths"] = names, widths
    keypoints = _reals(meta["common_keypoints"], "'common_keypoints'", (M,))
    if np.any(keypoints < 0) or np.any(keypoints > 1):
        raise _Bad("'common_keypoints' lie outside [0, 1]; they are progress values")
    out["common_keypoints"] = keypoints
    out["local_start_means"] = _reals(meta["local_start_means"], "'local_start_means'", (M, d))
    out["start_frame"] = _whole(meta, "start_frame", 0, M - 1)
    out["relevance_delay"] = _real(meta["relevance_delay"], "'relevance_delay'", -0.5, 0.5)
    if not isinstance(meta["transit_bridge"], bool):
        raise _Bad(f"'transit_bridge' = {meta['transit_bridge']!r}; expected true or false")
    out["transit_bridge"] = meta["transit_bridge"]
    bridges = meta["bridges"]
    if not isinstance(bridges, list):
        raise _Bad(f"'bridges' is {describe(bridges)}; expected a list")
    out["bridges"] = []
    for i, b in enumerate(bridges):
        what = f"bridge {i}"
        if not isinstance(b, dict):
            raise _Bad(f"{what} is {describe(b)}; expected an object")
        start, end = _real(b["start_phase"], f"{what}'s start_phase", 0, 1), _real(b["end_phase"], f"{what}'s end_phase", 0, 1)
        if start >= end:
            raise _Bad(f"{what} ends (progress {end}) before it starts ({start})")
        frame = b["frame"]
        if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < M:
            raise _Bad(f"{what}'s frame = {frame!r}; expected a frame index in [0, {M - 1}]")
        scales = _reals(b["tangent_scales"], f"{what}'s tangent_scales", (2,))
        out["bridges"].append(TransitBridge(start, end, frame, _reals(b["end_position"], f"{what}'s end_position", (d,)),
                                            _reals(b["end_heading"], f"{what}'s end_heading", (d,)),
                                            (float(scales[0]), float(scales[1])),
                                            _real(b["fit_error"], f"{what}'s fit_error", 0)))
    scores, bscores = meta["relevance_delay_scores"], meta["bridge_scores"]
    if scores is not None:
        pairs = _reals(scores, "'relevance_delay_scores'", (len(scores) if isinstance(scores, list) else -1, 2))
        out["relevance_delay_scores"] = {float(k): float(v) for k, v in pairs}
    else:
        out["relevance_delay_scores"] = None
    if bscores is not None:
        if not (isinstance(bscores, list) and all(isinstance(p, list) and len(p) == 2 and isinstance(p[0], bool)
                                                   for p in bscores)):
            raise _Bad(f"'bridge_scores' = {bscores!r}; expected [[true or false, score], ...]")
        out["bridge_scores"] = {k: _real(v, "a bridge score") for k, v in bscores}
    else:
        out["bridge_scores"] = None
    out["relevance_window"] = _real(meta["relevance_window"], "'relevance_window'", 0, 0.5)
    wscores = meta["relevance_window_scores"]
    if wscores is not None:
        pairs = _reals(wscores, "'relevance_window_scores'", (len(wscores) if isinstance(wscores, list) else -1, 2))
        out["relevance_window_scores"] = {float(k): float(v) for k, v in pairs}
    else:
        out["relevance_window_scores"] = None
    timings = meta.get("timings", {})
    out["timings"] = timings if isinstance(timings, dict) else {}
    # the tensors, against the header and each other
    t = {}
    for key, shape, kw in (("x_mean", (M, D), {}), ("x_scale", (M, D), {"positive": True}),
                           ("y_mean", (M, D), {}), ("y_scale", (M, D), {"positive": True}),
                           ("Z", (M, D, None, D), {}), ("lengthscale", (M, D, D), {"positive": True}),
                           ("outputscale", (M, D), {"positive": True}), ("noise", (M, D), {"nonnegative": True})):
        t[f"policy.{key}"] = _tensor(tensors, f"policy.{key}", shape, **kw)
    U = t["policy.Z"].shape[2]
    if U < 1:
        raise _Bad("tensor 'policy.Z' has no inducing points")
    t["policy.a"] = _tensor(tensors, "policy.a", (M, D, U))
    t["policy.B"] = _tensor(tensors, "policy.B", (M, D, U, U))
    t["relevance.Z"] = _tensor(tensors, "relevance.Z", (M, None, 1))
    V = t["relevance.Z"].shape[1]
    if V < 1:
        raise _Bad("tensor 'relevance.Z' has no inducing points")
    t["relevance.lengthscale"] = _tensor(tensors, "relevance.lengthscale", (M, 1), positive=True)
    t["relevance.outputscale"] = _tensor(tensors, "relevance.outputscale", (M,), positive=True)
    t["relevance.a"] = _tensor(tensors, "relevance.a", (M, V))
    t["train_states.0"] = _tensor(tensors, "train_states.0", (None, D))
    N = t["train_states.0"].shape[0]
    if N < 1:
        raise _Bad("tensor 'train_states.0' has no training states")
    for m in range(1, M):
        t[f"train_states.{m}"] = _tensor(tensors, f"train_states.{m}", (N, D))
    t["train_extras"] = _tensor(tensors, "train_extras", (N, sum(widths)))
    out["tensors"] = t
    return out


def load_parts(path) -> tuple[dict, dict]:
    """(header, checked values) of the skill file at `path`; anything wrong is a SkillFileError."""
    meta, tensors = read_skill_file(path)
    try:
        return meta, check_parts(meta, tensors)
    except KeyError as e:
        raise SkillFileError(f"{path} lacks {e}; the file is incomplete: {_AGAIN}") from None
    except (_Bad, SkillError) as e:
        raise SkillFileError(f"{path} holds a malformed skill ({e}); {_AGAIN}") from None


def _reason(e: BaseException) -> str:
    text = str(e).split("\n")[0][:200]
    return f"{type(e).__name__}: {text}" if text else type(e).__name__
