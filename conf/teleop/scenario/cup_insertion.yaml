# Right hand grasps cup A, lifts it, moves it over cup B and descends (ROBOT.md §5).
# Success: cup_insertion_success (axes within 1 cm and 10 deg, >= 50 % of B's depth, no drop).
name: cup_insertion
kind: task
