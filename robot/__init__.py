"""tpgp.robot: the Drake simulation of a Franka Panda re-shelving a milk carton,
Cartesian impedance control and attractor tracking."""
