"""TPGP settings as data: named presets in YAML (``skills/presets/NAME.yaml``) and ``key=value``
overrides, in the manner of Drake's ``hardware_sim`` scenarios.

    options = load_preset("paper")                      # {option: value}
    options = apply_overrides(options, ["beta=1.5"])
    skill = TPGP(**options)

A preset lists only what it changes from `TPGP`'s defaults; every key must be a flat TPGP
option (`skills.options.FLAT`), and the values are checked by `TPGP` itself.
"""

from __future__ import annotations

import os
import pathlib

import yaml

from .errors import SkillError, SkillFileError

PRESET_DIR = pathlib.Path(__file__).resolve().parent / "presets"


def preset_names() -> list[str]:
    """The presets shipped with tpgp."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def _fields() -> set[str]:
    from .options import FLAT

    return set(FLAT)


def _checked(options: dict, where: str) -> dict:
    if not isinstance(options, dict):
        raise SkillFileError(f"{where} holds a {type(options).__name__}; a preset is a mapping of TPGP options")
    unknown = sorted(set(options) - _fields())
    if unknown:
        raise SkillFileError(f"{where}: unknown TPGP option(s) {unknown}; known: {sorted(_fields())}")
    return dict(options)


def load_preset(name_or_path) -> dict:
    """The options of a shipped preset (by name) or of a YAML file (by path)."""
    text = str(name_or_path)
    path = pathlib.Path(text) if (os.sep in text or text.endswith((".yaml", ".yml"))) else PRESET_DIR / f"{text}.yaml"
    if not path.exists():
        raise SkillFileError(f"no TPGP preset {text!r}: {path} does not exist; name one of {preset_names()} "
                             "or pass the path of a YAML file")
    try:
        options = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise SkillFileError(f"{path} is not valid YAML ({e}); fix the file or pass another preset") from None
    return _checked(options, str(path))


def apply_overrides(options: dict, overrides) -> dict:
    """`options` with ``key=value`` texts applied; each value is parsed as YAML (``0.3``, ``true``,
    ``auto``)."""
    out = dict(options)
    for text in overrides or ():
        key, sep, value = str(text).partition("=")
        key = key.strip()
        if not sep or not key:
            raise SkillError(f"--set {text!r}: pass key=value, e.g. --set beta=1.5")
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as e:
            raise SkillError(f"--set {text!r}: the value is not valid YAML ({e})") from None
        out.update(_checked({key: parsed}, f"--set {text!r}"))
    return out


def tpgp_options(config=None, overrides=None) -> dict:
    """The TPGP options of `config` (a preset name or YAML path; None: the defaults) with `overrides`."""
    return apply_overrides(load_preset(config) if config else {}, overrides)
