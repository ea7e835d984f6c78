# The reward of one rollout (0 is best, rewards are negative) and its terms.
std_msgs/Header header
string rollout_id
string task
bool success
string message
float64 reward
# Named terms that sum to reward, e.g. ["acc", "shape", "wrinkle"] for towel_fold.
string[] term_names
float64[] term_values
# Measurements that are not reward terms (not summed), e.g. for towel_fold
# side_a, side_b [m] of the bounding rectangle, fill_ratio, wrinkle_indicator.
string[] metric_names
float64[] metric_values
