"""symlearn_ros."""
