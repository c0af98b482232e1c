"""``clothfling bench``: throughput and physics-quality figures as JSON, never timed assertions.

One module per group of sections: ``runner`` (options, the section table, the cloth and feature
sections), ``swing`` (the timed swing scene they, ``gpu`` and ``materials`` run), ``scenes``
(scripted motions), ``fidelity`` (the motion suite on both backends), ``landing``, ``task`` (motion
layer and whole episodes) and ``difficulty`` (fixed vs length-aware placements).
"""

from clothfling.bench.runner import SECTIONS, BenchOpts, register, run

__all__ = ["SECTIONS", "BenchOpts", "register", "run"]
