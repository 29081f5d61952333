# Re-shelving a food can (6.6 cm across, 12 cm tall, 0.35 kg): a cylinder, grasped from above
# at any yaw. Its tag lies on the lid (id 30, models/tags/can_tags.sdf), so its yaw is the tag's.
directives:
- add_directives:
    file: package://tpgp_models/scene/room.dmd.yaml
- add_model:
    name: can
    file: package://tpgp_models/scene/can.sdf
    default_free_body_pose:
      can:
        translation: [0.50, -0.05, 0.06]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
- add_directives:
    file: package://tpgp_models/tags/can_tags.dmd.yaml
- add_directives:
    file: package://tpgp_models/tags/goal_tags.dmd.yaml
object:
  model: can
  body: can
  shape: cylinder
  size: [0.066, 0.066, 0.12]
  mass: 0.35
  first_tag_id: 30
  visual_margin: 0.0
sampling:
  carton_x: [0.35, 0.65]
  carton_y: [-0.20, 0.10]
  carton_yaw_deg: [-45.0, 45.0]
  goal_along_board: [-0.25, 0.15]
  goal_into_board: -0.03
goal_board_frame: shelf::top_board_surface
