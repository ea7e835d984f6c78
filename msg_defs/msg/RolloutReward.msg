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
