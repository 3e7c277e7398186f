"""alight: vision-based quadrotor landing on a moving platform outdoors."""
__version__ = "0.1.0"
