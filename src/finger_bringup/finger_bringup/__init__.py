"""Bring-up of the soft-finger graph: run descriptions and the process launcher (no rclpy here)."""
