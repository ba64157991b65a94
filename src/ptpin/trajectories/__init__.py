"""Joint-space reference trajectories: position, velocity and acceleration at any t.

- :class:`Sinusoid`, :class:`Constant`: analytic;
- :class:`Quintic`: rest-to-rest minimum-jerk move;
- :class:`MinimumJerk`: minimum-jerk path through via points with durations;
- :class:`Spline`: cubic spline through waypoints; :func:`from_csv` reads one.

Positions of continuous joints are angles (any real value; errors are
wrapped to (-pi, pi]). :func:`ptpin.constraints.check_reference` refuses a
reference that leaves a robot's limits.
"""

from .base import ReferenceSample, Trajectory
from .polynomial import MinimumJerk, Quintic
from .sinusoid import Constant, Sinusoid
from .spline import Spline, from_csv

__all__ = [
    "Constant",
    "MinimumJerk",
    "Quintic",
    "ReferenceSample",
    "Sinusoid",
    "Spline",
    "Trajectory",
    "from_csv",
]
