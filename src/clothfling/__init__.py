"""clothfling: dynamic bimanual cloth flinging with DMPs and PPO, on NVIDIA Warp."""

from clothfling.config import ConfigError

__all__ = ["ConfigError", "__version__"]
__version__ = "0.1.0"
