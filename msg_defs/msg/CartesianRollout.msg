# One arm's end-effector trajectory of one rollout, in the robot base frame
# (header.frame_id, REP 103: metres). Both arms of a rollout carry the same
# rollout_id and the same start_time, so they start at the same instant.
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
# Open the gripper (release what it holds) when the trajectory ends.
bool release_at_end
