# One arm's end-effector trajectory of one rollout, in the robot base frame
# (header.frame_id, REP 103: metres). Both arms of a rollout carry the same
# rollout_id and the same start_time, so they start at the same instant.
# header.stamp: when the approach to the first point begins (sim time); until
# then the arm holds where it is. Zero, or a time already past when the goal is
# planned: at once, from the measured state.
std_msgs/Header header
string rollout_id
# "left" or "right"
string arm
# Common start time of both arms (sim time from /clock).
builtin_interfaces/Time start_time
# Sampling period of positions [s]; positions[i] is the target at start_time + i*dt.
float64 dt
geometry_msgs/Point[] positions
# End-effector orientation to hold during the rollout (the demonstrated one),
# used when use_orientation is true; otherwise the executor holds the arm's
# home orientation (gripper pointing down).
bool use_orientation
geometry_msgs/Quaternion orientation
# The arm carries something through the trajectory: its gripper closes where the
# trajectory starts (on what lies there, e.g. the towel) and opens after the last point.
bool release_at_end
