# Published on /learner/progress after every policy update (and on state changes).
uint8 STATE_IDLE=0
uint8 STATE_STARTING=1
uint8 STATE_RUNNING=2
uint8 STATE_COMPLETED=3
uint8 STATE_STOPPED=4
uint8 STATE_FAILED=5

std_msgs/Header header
string run_id
string strategy
string task
string surface
uint8 state
# Index of the update just completed (0 = the initial policy's rollouts).
uint32 update_index
uint32 n_updates
# Rewards of this update's rollouts (failed rollouts are NaN).
float64[] rewards
float64 mean_reward
# 95 % confidence interval of the mean reward (Student t).
float64 ci95_low
float64 ci95_high
# Reward of the current mean policy, if evaluated (NaN otherwise).
float64 mean_policy_reward
# KL(new || old) achieved by this REPS update.
float64 kl
string message
