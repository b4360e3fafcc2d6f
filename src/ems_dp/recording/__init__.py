"""Recordings: rosbag2-compatible MCAP bags (bag) and their replay through the planner core (replay)."""
