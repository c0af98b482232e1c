"""The grid-cloth XPBD backends: one solver, three implementations (``warp``, ``block``, ``numba``).

Shared by all three: the solver shortcuts (``shortcuts``), the scalar record of a frame
(``params.FrameParams``); shared by the two Warp ones: the distance constraints (``constraints``) and
the contact funcs (``contact``). Each implementation is entered through its ``backend`` module.
"""
