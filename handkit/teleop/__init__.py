"""Teleoperation: robot models, IK, the servo / simulation loop and its log, the session that wires
them to the mapping, scenarios and scoring."""
