"""XPBD in Warp, one block of lanes per env, shaped for GPUs (``backend.BlockXpbdCloth``)."""
