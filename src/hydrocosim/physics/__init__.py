"""Physics core of hydrocosim: pure functions on floats, standard library only.

This package is bundled into every FMU's resources, so it must never import
numpy, scipy or anything outside the Python standard library.
"""
