# Paper B Table II: interactive ASL gesture -> stored posture of the five-finger hand.
# The paper shows the postures only as photos; the commands are the project's choices:
# hand = 6 Inspire commands in rad, order (thumb_rotation, thumb_bend, index, middle, ring, little),
# ranges thumb_rotation 0-1.30, thumb_bend 0-0.68, fingers 0-1.62, 0 = open.
# Mirrors handkit.teleop.mapping.PAPER_B_POSTURES.
"5": {meaning: relax, hand: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
"C": {meaning: hold, hand: [0.9, 0.25, 0.75, 0.75, 0.75, 0.75]}
"7": {meaning: pinch, hand: [1.1, 0.4, 0.85, 0.85, 0.0, 0.0]}
"F": {meaning: nip1, hand: [1.15, 0.5, 1.05, 0.0, 0.0, 0.0]}
"O": {meaning: nip2, hand: [1.2, 0.45, 0.95, 0.95, 0.95, 0.95]}
"R": {meaning: buckle1, hand: [0.9, 0.55, 0.0, 0.0, 1.6, 1.6]}
"D": {meaning: buckle2, hand: [1.0, 0.5, 0.0, 1.2, 1.2, 1.2]}
