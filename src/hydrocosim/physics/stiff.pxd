# Cython augmenting file of stiff.py: compiled as it is, every value a Python object (the pure module's
# arithmetic and errors), for the compiled build of the FMUs' core (hydrocosim.build)
