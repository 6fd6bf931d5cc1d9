"""sb3-silri: human-in-the-loop reinforcement learning for robot arms on Stable-Baselines3."""

from importlib.metadata import PackageNotFoundError, version

from sb3_silri.conrft import ConRFT
from sb3_silri.hg_dagger import HGDAgger
from sb3_silri.hil_serl import HILSERL
from sb3_silri.silri import SiLRI

try:
    __version__ = version("sb3-silri")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0"

__all__ = ["HILSERL", "ConRFT", "HGDAgger", "SiLRI", "__version__"]
