"""clothfling: dynamic bimanual cloth flinging with DMPs and PPO, on NVIDIA Warp."""

from clothfling.config import ConfigError

__all__ = ["ConfigError", "__version__"]
__version__ = "0.2.0"
"""The one place the version is written (pyproject.toml reads it; CHANGELOG.md says what changed)."""
