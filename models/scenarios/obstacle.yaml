# The milk carton with an obstacle on the table between it and the shelf: a toolbox 16 x 8 x
# 26 cm (models/scene/obstacle_box.sdf) in the path of the carry. The demonstrator carries the
# carton over it (`obstacles`); the carton is sampled clear of it (y <= 0.0: the open hand
# around the carton keeps 7 cm from it).
directives:
- add_directives:
    file: package://tpgp_models/scene/room.dmd.yaml
- add_model:
    name: obstacle
    file: package://tpgp_models/scene/obstacle_box.sdf
- add_weld:
    parent: world
    child: obstacle::obstacle
    X_PC:
      translation: [0.47, 0.21, 0.0]
- add_model:
    name: milk_carton
    file: package://tpgp_models/scene/milk_carton.sdf
    default_free_body_pose:
      carton:
        translation: [0.50, -0.10, 0.10]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
- add_directives:
    file: package://tpgp_models/tags/tags.dmd.yaml
sampling:
  carton_x: [0.35, 0.65]
  carton_y: [-0.20, 0.0]
  carton_yaw_deg: [-45.0, 45.0]
  goal_along_board: [-0.25, 0.15]
  goal_into_board: -0.03
goal_board_frame: shelf::top_board_surface
obstacles: [obstacle]
