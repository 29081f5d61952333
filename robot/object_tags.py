"""The AprilTags of a scenario's object: their layout for perception and their decal model files.

A scenario's object (`robot.scenario.ObjectSpec`) carries its tags by a rule of its shape
(`perception.tags.box_tags`: one high on each side face and one on top; `cylinder_tags`: one on
the lid), numbered from its ``first_tag_id``. The goal marker's tag is the same in every
scenario. `tag_layout` is what perception fuses; the decals the cameras see are model files
under ``models/tags/`` that the scenario's directives weld on: ``<model>_tags.sdf`` with one
OBJ, MTL and PNG per tag, welded by ``<model>_tags.dmd.yaml``. Write them for a scenario with

    python -m robot.object_tags models/scenarios/my_scenario.yaml     # or a shipped name

(without arguments: every shipped scenario's; the milk carton's are `python -m perception.tags`'s).
"""

from __future__ import annotations

import argparse
import pathlib

from perception import tags

from robot.scenario import ObjectSpec, Scenario, ScenarioError, load_scenario, shipped_scenarios

__all__ = ["object_tags", "tag_layout", "object_decal_files", "write_object_decal_files"]


def object_tags(obj: ObjectSpec) -> tuple:
    """The `perception.tags.TagSpec`s of the object, welded to its body (perception's object "carton");
    for the milk carton (`ObjectSpec()`) those of `perception.tags.CARTON_TAGS`."""
    body = f"{obj.model}::{obj.body}"
    if obj.shape == "box":
        return tags.box_tags(obj.first_tag_id, obj.size, body, margin=obj.visual_margin)
    if obj.shape == "cylinder":
        return tags.cylinder_tags(obj.first_tag_id, obj.size[0], obj.size[2], body)
    raise ScenarioError(f"object shape {obj.shape!r}; choose one of box, cylinder")


def tag_layout(scenario: Scenario) -> tuple:
    """Perception's tag layout of the scenario: its object's tags and the goal marker's."""
    layout = object_tags(scenario.object) + tags.GOAL_TAGS
    tags.check_layout(layout)
    return layout


def object_decal_files(obj: ObjectSpec) -> dict:
    """The object's decal model (``<model>_tags.sdf``, each tag's OBJ, MTL, PNG) and the directives
    that weld it on (``<model>_tags.dmd.yaml``): {file name: text, or an RGB image for PNGs}."""
    name = f"{obj.model}_tags"
    parent = f"{obj.model}::{obj.body}"
    files = tags.decal_files(name, parent, object_tags(obj))
    files[f"{name}.dmd.yaml"] = tags.directives_text([(name, parent)])
    return files


def write_object_decal_files(scenario: "str | pathlib.Path", directory: pathlib.Path = tags.TAGS_DIR) -> list:
    """Write the decal files of a scenario's object into ``directory``; the paths written."""
    obj = load_scenario(scenario).object
    if obj == ObjectSpec():
        return []  # the milk carton's are perception.tags' own files
    return tags.write_files(object_decal_files(obj), directory)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m robot.object_tags", description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", help="scenario names or YAML files (default: every shipped one)")
    parser.add_argument("--out", type=pathlib.Path, default=tags.TAGS_DIR, help="folder (default models/tags)")
    args = parser.parse_args(argv)
    for scenario in args.scenarios or shipped_scenarios():
        for path in write_object_decal_files(scenario, args.out):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
