"""XPBD on the CPU's vector units: numba and hand-built LLVM over 16 envs (``backend.XpbdCpuCloth``)."""
