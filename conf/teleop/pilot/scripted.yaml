# Scripted pilot (handkit.teleop.pilots): analytic hand stream of the scenario's path / keyframes.
# Disturbances (all pilots): noise_mm joint noise; dropouts [{start_s, end_s, kind: missing|nan, side: null|left|right}];
# swaps [[start_s, end_s], ...] wrong-side labels. jitter_s (scripted only): capture-time jitter std.
name: scripted
reference_kp: 1.0     # the stream is drawn so that this position gain maps it onto the scenario path;
                      # another mapping.kp scales the robot motion (a gain sweep changes what the robot does)
gesture: "5"          # hand preset of the move paths (the task keyframes pose the fingers themselves)
noise_mm: 0.0
jitter_s: 0.0
dropouts: []
swaps: []
