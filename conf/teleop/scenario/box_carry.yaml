# Bimanual box carry (ROBOT.md §5): approach, squeeze, lift 10 cm, translate 20 cm, set down, release.
# Success: box_carry_success (rise >= 80 % of the hand lift, slip < 10 mm, tilt < 10 deg, held 2 s).
name: box_carry
kind: task
