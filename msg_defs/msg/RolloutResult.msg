# What one arm executor reports after executing a CartesianRollout.
std_msgs/Header header
string rollout_id
string arm
bool success
# Human-readable reason when success is false (unreachable point, limit, timeout, cancel).
string message
# Sim time at which the commanded trajectory started (the rollout's common start time).
builtin_interfaces/Time start_time
# Sampling period of the arrays below [s].
float64 dt
# Executed end-effector positions, one per sample [m].
geometry_msgs/Point[] executed_positions
# End-effector tracking error against the commanded positions [m].
float64 rms_tracking_error
float64 max_tracking_error
# Executed joint accelerations, row-major (n_samples x n_joints) [rad/s^2] (for R_acc).
uint32 n_joints
float64[] joint_accelerations
# Executed joint positions, row-major (n_samples x n_joints) [rad].
float64[] joint_positions
