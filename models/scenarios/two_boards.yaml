# The milk carton onto a shelf with two open boards at different heights (models/scene/
# stepped_shelf.sdf): the goal lies on the low board, 8 cm above the table top (today's top
# board: 20 cm); the high board (28 cm) stands at the shelf's far left, beside it.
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
    file: package://tpgp_models/scene/stepped_shelf.sdf
- add_weld:
    parent: world
    child: shelf::shelf
    X_PC:
      translation: [0.35, 0.50, -0.75]
- add_model:
    name: goal
    file: package://tpgp_models/scene/goal_marker.sdf
- add_weld:
    parent: shelf::low_board_surface
    child: goal::goal_marker
    X_PC:
      translation: [0.0, -0.03, 0.0]
- add_model:
    name: milk_carton
    file: package://tpgp_models/scene/milk_carton.sdf
    default_free_body_pose:
      carton:
        translation: [0.50, -0.05, 0.10]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
- add_directives:
    file: package://tpgp_models/tags/tags.dmd.yaml
sampling:
  carton_x: [0.35, 0.65]
  carton_y: [-0.20, 0.10]
  carton_yaw_deg: [-45.0, 45.0]
  # along the low board from its centre (world x 0.45): world x 0.30 to 0.50, so the hand
  # placing the carton keeps clear of the step up to the high board (x 0.15)
  goal_along_board: [-0.15, 0.05]
  goal_into_board: -0.03
goal_board_frame: shelf::low_board_surface
# the carry clears the shelf's boxes where it passes above them (the high board's, if ever)
obstacles: [shelf]
