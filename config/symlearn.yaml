# Parameters of the symlearn_ros node system, in rcl's params-file form.
#
# `ros2 launch symlearn_ros symlearn.launch.py` and `symlearn up` hand this file to every node
# (--params-file). Each node reads its parameters at start-up, so they are read-only while it runs
# (`ros2 param set` is refused), except demo_recorder's `task` and `robot`. Numbers carry their accepted
# ranges: `ros2 param describe /sim_bridge control_rate`, or `python -m symlearn_ros.nodes.<module> --help`.
#
# The keys under /** are those a session sets: the launch arguments use_sim_time, mode, data_dir and
# robots, and symlearn up's --data-dir, --realtime, --no-respawn and --robots. They must stay under /**: a
# launch file passes its values under /**, and rcl lets a key in a node's own section win over /**.
/**:
  ros__parameters:
    use_sim_time: true            # every node's clock follows /clock, which sim_bridge publishes
    data_dir: symlearn_data       # demonstrations, runs and rollout images
    mode: lockstep                # sim_bridge: lockstep (deterministic) or realtime
    resume_interrupted: false     # learner: resume the last interrupted run at start (when nodes are respawned)
    robots: [""]                  # learner, demo_recorder: robot namespaces (--robots N: robot0 ... robotN-1); "": the only robot
    reset_every_rollout: false    # learner: reset the sim before every rollout, path tasks too (set for more than one robot)

sim_bridge:
  ros__parameters:
    control_rate: 500.0           # [Hz]
    physics_substeps: 1
    command_timeout: 0.5          # [s, wall] lockstep: wait for an arm's command before holding its last one
    watchdog_timeout: 0.1         # [s, sim] without a command before an arm is held
    clock_rate: 100.0             # [Hz, sim]
    joint_state_rate: 100.0       # [Hz, sim] composed_robot outside demonstrations (over DDS: every step)
    camera_rate: 5.0              # [Hz, sim] while a towel scene is loaded
    camera_noise: true
    seed: 0
    task: ""                      # scene loaded at start (towel_fold), or none
    robot_dir: ""                 # default: the installed share/symlearn_ros/urdf
    idle_rate: 10.0               # [steps/s, wall] lockstep with no goal, demonstration or reset (100000: no pacing)
    idle_after: 2.0               # [s, wall and sim both] after the last activity before the pace drops

robot_state_publisher:
  ros__parameters:
    publish_frequency: 50.0       # [Hz, sim] of /tf
    robot_dir: ""

left/arm_executor:
  ros__parameters:
    arm: left
    robot_dir: ""
    ik_tolerance: 0.001           # [m]
    feedback_rate: 10.0           # [Hz, wall]
    state_timeout: 5.0            # [s, wall]
    max_points: 10000
    path_tolerance: 0.1           # [rad] FollowJointTrajectory defaults, for a goal's 0 tolerances
    goal_tolerance: 0.01          # [rad]
    goal_velocity_tolerance: 0.01 # [rad/s]
    goal_time_tolerance: 1.0      # [s]
    start_slack: 0.1              # [s, sim] a start stamp this far in the past means now

right/arm_executor:
  ros__parameters:
    arm: right
    robot_dir: ""
    ik_tolerance: 0.001
    feedback_rate: 10.0
    state_timeout: 5.0
    max_points: 10000
    path_tolerance: 0.1
    goal_tolerance: 0.01
    goal_velocity_tolerance: 0.01
    goal_time_tolerance: 1.0
    start_slack: 0.1

demo_recorder:
  ros__parameters:
    task: ""                      # set before each recording (symlearn demo record does)
    robot: ""                     # the robot of the next recording, one of robots ("": the first; demo record --robot K)
    sample_rate: 100.0            # [Hz, sim] of the saved arrays
    min_samples: 20
    robot_dir: ""

reward_evaluator:
  ros__parameters:
    settle_time: 1.0              # [s, sim] towel: after the rollout's end, before the scoring frame
    image_timeout: 60.0           # [s, wall]
    frame_window: 4.0             # [s, sim] frames kept for scoring
    save_images: true
    true_surface_seed: -1         # path tasks: -1 the design surface, >= 0 its perturbation (unknown surface)

learner:
  ros__parameters:
    demo_source: recorder         # recorder: demos over /demo_recorder/list and /get (any host); files: <data_dir>/demos
    approach_time: 2.0            # [s, sim]
    approach_time_after_reset: 0.5
    rollout_timeout: 120.0        # [s, wall]
    service_timeout: 30.0         # [s, wall] reset, reward and (demo_source recorder) the recorder's services
    result_grace: 5.0             # [s, sim]
    retry_pause: 2.0              # [s, wall]
    robot_dir: ""
