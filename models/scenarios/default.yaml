# The default re-shelving scenario (robot.scenario.load_scenario). The world
# frame is the Panda's base; see models/scene/reshelving.dmd.yaml.
directives:
- add_directives:
    file: package://tpgp_models/scene/reshelving.dmd.yaml
# AprilTag decals on the carton and the goal marker (perception's models).
- add_directives:
    file: package://tpgp_models/tags/tags.dmd.yaml
plant_config:
  time_step: 0.001
  contact_model: point
  discrete_contact_approximation: sap
# Cameras are added by perception (perception.cameras.default_camera_configs)
# through build_station(camera_configs=...), or listed here by name.
cameras: {}
sampling:
  carton_x: [0.35, 0.65]
  carton_y: [-0.20, 0.10]
  carton_yaw_deg: [-45.0, 45.0]
  goal_along_board: [-0.25, 0.15]
  goal_into_board: -0.03
goal_board_frame: shelf::top_board_surface
q0: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]
