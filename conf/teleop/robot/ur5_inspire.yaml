# Paper B's setup: one UR5-like 6-DoF arm with an Inspire-like hand (the pilot's right hand drives it).
name: ur5_inspire
arms: [right]
arm_kp: [2000.0, 2000.0, 1000.0, 300.0, 300.0, 300.0]
