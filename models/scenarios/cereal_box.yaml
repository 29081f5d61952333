# Re-shelving a cereal box (19 x 6 x 25 cm, 0.4 kg) instead of the milk carton: an oblong box the
# hand grasps across its 6 cm side, so only two of its four side pairs offer a grasp. Its tags:
# one high on each side face and one on top (ids 20-24, models/tags/cereal_box_tags.sdf).
directives:
- add_directives:
    file: package://tpgp_models/scene/room.dmd.yaml
- add_model:
    name: cereal_box
    file: package://tpgp_models/scene/cereal_box.sdf
    default_free_body_pose:
      box:
        translation: [0.50, -0.05, 0.125]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
- add_directives:
    file: package://tpgp_models/tags/cereal_box_tags.dmd.yaml
- add_directives:
    file: package://tpgp_models/tags/goal_tags.dmd.yaml
object:
  model: cereal_box
  body: box
  shape: box
  size: [0.19, 0.06, 0.25]
  mass: 0.4
  first_tag_id: 20
  visual_margin: 0.0
sampling:
  carton_x: [0.35, 0.65]
  carton_y: [-0.20, 0.10]
  carton_yaw_deg: [-45.0, 45.0]
  goal_along_board: [-0.25, 0.15]
  goal_into_board: -0.03
goal_board_frame: shelf::top_board_surface
