"""Perception: scoring a towel fold from the roof Kinect's colour and depth images."""

from symlearn_ros.perception.towel_reward import (
    A_REF,
    B_REF,
    RectangleFit,
    TowelRewardConfig,
    fit_rectangle,
    r_acc,
    r_shape,
    r_wrinkle,
    reference_sides,
    segment_towel,
    towel_reward,
)

__all__ = [
    "A_REF",
    "B_REF",
    "RectangleFit",
    "TowelRewardConfig",
    "fit_rectangle",
    "r_acc",
    "r_shape",
    "r_wrinkle",
    "reference_sides",
    "segment_towel",
    "towel_reward",
]
