"""XPBD in Warp, one thread per env: the reference and the CUDA path (``backend.XpbdCloth``)."""
