"""Physics: the tissue FEM, the needle carriage and its forces, the out-of-plane motion.

- :mod:`.mesh`: the union-jack grid mesh over the insertion ROI and point embedding.
- :mod:`.tissue`: linear-elastic FEM (M a = F - K u - C v), generalized-alpha integrator.
- :mod:`.forces`: the needle-tissue force law (puncture, shaft friction, cutting).
- :mod:`.needle`: the robot's insertion axis (pymunk) coupled to the tissue.
- :mod:`.out_of_plane`: the needle's offset and tilt against the image plane.
"""

from __future__ import annotations

from needle_gym.physics.forces import NeedleForces
from needle_gym.physics.needle import (
    MODES,
    InsertionSim,
    InsertionState,
    constant_velocity_insertion,
)
from needle_gym.physics.out_of_plane import OutOfPlaneEvent, OutOfPlaneProcess
from needle_gym.physics.tissue import Tissue

__all__ = ["MODES", "InsertionSim", "InsertionState", "NeedleForces", "OutOfPlaneEvent",
           "OutOfPlaneProcess", "Tissue", "constant_velocity_insertion"]
