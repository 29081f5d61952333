# The re-shelving room without its object (models/scene/reshelving.dmd.yaml less the milk
# carton): floor, table, shelf and the goal marker on the shelf's top board, in the Panda's base
# frame (the world origin is the base of panda_link0 on the table top). A scenario adds its
# object (robot.scenario.ObjectSpec) and the tag decals; see docs/scenarios.md.
directives:
- add_model:
    name: floor
    file: package://tpgp_models/scene/floor.sdf
- add_weld:
    parent: world
    child: floor::floor
    X_PC:
      translation: [0.0, 0.0, -0.75]
- add_model:
    name: table
    file: package://tpgp_models/scene/table.sdf
- add_weld:
    parent: world
    child: table::table_top
    X_PC:
      translation: [0.30, -0.10, 0.0]
- add_model:
    name: shelf
    file: package://tpgp_models/scene/shelf.sdf
- add_weld:
    parent: world
    child: shelf::shelf
    X_PC:
      translation: [0.35, 0.50, -0.75]
- add_model:
    name: goal
    file: package://tpgp_models/scene/goal_marker.sdf
- add_weld:
    parent: shelf::top_board_surface
    child: goal::goal_marker
    X_PC:
      translation: [0.0, -0.03, 0.0]
