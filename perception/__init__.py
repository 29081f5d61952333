"""tpgp.perception: frame poses from rendered camera images (AprilTags)."""
