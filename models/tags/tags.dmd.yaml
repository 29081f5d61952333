# AprilTag decals welded to the carton and the goal marker (owned by perception).
directives: []
