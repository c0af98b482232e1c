"""Newton's ``SolverVBD`` behind ``ClothBackend``: the reference backend (``backend.VbdCloth``)."""
