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
    unknown = sorted(map(str, set(options) - _fields()))
    if unknown:
        raise SkillFileError(f"{where}: unknown TPGP option(s) {unknown}; known: {sorted(_fields())}")
    return dict(options)


def load_preset(name_or_path) -> dict:
    """The options of a shipped preset (by name) or of a YAML file (by path). A preset that is
    missing, unreadable, not UTF-8 YAML or not a mapping of TPGP options is a `SkillFileError`."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise SkillFileError(f"preset {name_or_path!r}: pass a preset name ({preset_names()}) or a YAML file's path")
    text = os.fspath(name_or_path)
    if not isinstance(text, str) or "\0" in text:
        raise SkillFileError(f"preset {text!r}: pass a preset name ({preset_names()}) or a YAML file's path")
    path = pathlib.Path(text) if (os.sep in text or text.endswith((".yaml", ".yml"))) else PRESET_DIR / f"{text}.yaml"
    try:
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "does not exist"
            raise SkillFileError(f"no TPGP preset {text!r}: {path} {what}; name one of {preset_names()} "
                                 "or pass the path of a YAML file")
        raw = path.read_bytes()
    except OSError as e:
        raise SkillFileError(f"TPGP preset {text!r} could not be read ({e.strerror or e}); name one of "
                             f"{preset_names()} or pass the path of a YAML file") from None
    try:
        options = yaml.safe_load(raw.decode("utf-8")) or {}
    except UnicodeDecodeError:
        raise SkillFileError(f"{path} is not UTF-8 text; a preset is a YAML file of TPGP options") from None
    except (yaml.YAMLError, RecursionError) as e:
        raise SkillFileError(f"{path} is not valid YAML ({e}); fix the file or pass another preset") from None
    return _checked(options, str(path))


def apply_overrides(options: dict, overrides) -> dict:
    """`options` with ``key=value`` texts applied; each value is parsed as YAML (``0.3``, ``true``,
    ``auto``)."""
    out = dict(options)
    if isinstance(overrides, str):
        overrides = [overrides]
    if overrides is not None and not isinstance(overrides, (list, tuple)):
        raise SkillError(f"overrides are a {type(overrides).__name__}; pass a list of key=value texts")
    for text in overrides or ():
        if not isinstance(text, str):
            raise SkillError(f"--set {text!r}: pass key=value text, e.g. --set beta=1.5")
        key, sep, value = text.partition("=")
        key = key.strip()
        if not sep or not key:
            raise SkillError(f"--set {text!r}: pass key=value, e.g. --set beta=1.5")
        try:
            parsed = yaml.safe_load(value)
        except (yaml.YAMLError, RecursionError) as e:
            raise SkillError(f"--set {text!r}: the value is not valid YAML ({e})") from None
        out.update(_checked({key: parsed}, f"--set {text!r}"))
    return out


def tpgp_options(config=None, overrides=None) -> dict:
    """The TPGP options of `config` (a preset name or YAML path; None: the defaults) with `overrides`."""
    return apply_overrides(load_preset(config) if config else {}, overrides)
