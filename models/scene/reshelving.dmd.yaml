# The re-shelving scene, in the Panda's base frame: the world origin is the
# base of panda_link0, standing on the table top (z = 0); the floor is 0.75 m
# below. The shelf stands on the floor to the robot's left (+y), its boards
# running along x, its open front facing the robot. The Panda itself is added
# by robot.panda.add_panda (its converted model lives in a user cache).
# The goal weld and the carton pose below are defaults: a sampled
# configuration replaces them (robot.scenario.configured_directives).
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
- add_model:
    name: milk_carton
    file: package://tpgp_models/scene/milk_carton.sdf
    default_free_body_pose:
      carton:
        translation: [0.50, -0.05, 0.10]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
