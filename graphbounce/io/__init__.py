"""File formats: ROS bags (rosbags), TUM trajectories, JSON; every output written atomically."""
