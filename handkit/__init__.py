"""handkit: vision-based hand motion capture and robot teleoperation research framework."""

__version__ = "0.1.0"
