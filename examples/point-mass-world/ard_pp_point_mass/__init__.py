"""A bring-your-own-world example for ard-pp: a 2-D point robot planned by ard-pp's own MPC.

Installed, it registers the world `point-mass` in the entry-point group `ard_pp.worlds`.
"""

from ard_pp_point_mass.world import PointMassWorld

__all__ = ["PointMassWorld"]
__version__ = "0.1.0"
