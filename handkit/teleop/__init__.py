"""Teleoperation: robot models, IK, the servo / simulation loop, scenarios and scoring inputs."""
