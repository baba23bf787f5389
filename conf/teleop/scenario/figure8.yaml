# "Move teleoperation" (ROBOT.md §5): a figure8 of radius r in the robot's vertical y-z plane, arms mirrored,
# orientation held. Scored against the ideal human-scaled path (the mapping part of the tracking error).
name: figure8
kind: move
shape: figure8
radius_m: 0.10
period_s: 5.0        # one loop per period (paper B: 5 s; ROBOT.md also asks for 2 s)
duration_s: 10.0
