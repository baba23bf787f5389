# Baxter's two 7-DoF arms with an Inspire-like hand each (handkit.teleop.robot.build_robot).
# arm_kp: the position-servo stiffness the benchmark is scored with (N m / rad, s0..w2; kv = sqrt(kp));
# checked against the built model.
name: baxter_inspire
arms: [left, right]
arm_kp: [800.0, 800.0, 400.0, 400.0, 150.0, 150.0, 150.0]
