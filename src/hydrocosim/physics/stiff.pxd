# Cython augmenting file of stiff.py: compiled as it is (every value a Python object: the same arithmetic and errors as
# the pure module), for the compiled build of the FMUs' core (hydrocosim.build)
