"""rilnav: Reinforcement Imitation Learning (DQN + behaviour cloning + a learned gate) in dynamic grid worlds.

Importing rilnav registers the Gymnasium id `rilnav/GridNav-v0` (single and native vector env).
"""

from rilnav.env.config import GridNavConfig
from rilnav.env.registration import register_envs

__version__ = "0.1.0"
__all__ = ["GridNavConfig", "__version__"]

register_envs()
