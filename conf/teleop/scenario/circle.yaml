# "Move teleoperation" (ROBOT.md §5): a circle of radius r in the robot's vertical y-z plane, arms mirrored,
# orientation held. Scored against the ideal human-scaled path (the mapping part of the tracking error).
name: circle
kind: move
shape: circle
radius_m: 0.10
period_s: 5.0        # one loop per period (paper B: 5 s; ROBOT.md also asks for 2 s)
duration_s: 10.0
