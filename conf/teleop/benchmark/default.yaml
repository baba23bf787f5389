# The fixed benchmark settings that set the scores (ROBOT.md §5). The app checks every value against
# the built model and writes the values read from the model (and the log's frame rate) into metrics.json.
timestep: 0.002             # physics step, s
frame_rate: 30.0            # control / pilot frames per second
cone: elliptic
impratio: 10.0
noslip_iterations: 8
gravcomp: 1.0               # gravity compensation on every robot body
finger_kp: 20.0             # finger position servos
contact_condim: 4           # hand and object geoms
contact_friction: [1.0, 0.05, 0.0001]   # sliding, torsional, rolling
warmup_s: 1.0               # left out of every score
ik:
  damping: 0.01
  iterations: 1
  max_step: 0.5
