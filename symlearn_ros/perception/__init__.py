"""Perception: scoring a towel fold from the roof Kinect's colour and depth images."""

from symlearn_ros.perception.towel_reward import (
    RectangleFit,
    TowelRewardConfig,
    fit_rectangle,
    r_acc,
    r_shape,
    r_wrinkle,
    segment_towel,
    towel_reward,
)

__all__ = [
    "RectangleFit",
    "TowelRewardConfig",
    "fit_rectangle",
    "r_acc",
    "r_shape",
    "r_wrinkle",
    "segment_towel",
    "towel_reward",
]
