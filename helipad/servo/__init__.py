"""Image-based visual servoing, split as ViSP splits it (paper section 5).

* ``features``: a feature knows its value ``s`` and its interaction matrix ``L(s, Z)``;
* ``task``: stacks the features, chooses ``L`` and gives ``e``, ``L`` and ``L⁺e``;
* ``controller``: the gain, integral and damping that turn ``L⁺e`` into a twist;
* ``robot``: the drone the twist is handed to (camera mount, body bounds, frames).

``helipad.ibvs.IbvsController`` puts the four together for one step.
"""

from helipad.servo.controller import Command, Gain, PidController
from helipad.servo.features import PointFeatures, interaction_matrix
from helipad.servo.robot import BEBOP2_MOUNT, CameraMount, DroneRobot
from helipad.servo.task import INTERACTION_CHOICES, FeatureTask, InteractionChoice, TaskError

__all__ = [
    "BEBOP2_MOUNT",
    "INTERACTION_CHOICES",
    "CameraMount",
    "Command",
    "DroneRobot",
    "FeatureTask",
    "Gain",
    "InteractionChoice",
    "PidController",
    "PointFeatures",
    "TaskError",
    "interaction_matrix",
]
