"""hydrocosim: valve-controlled hydraulic cylinders driving multi-link mechanisms as FMI 2.0 co-simulation units.

This file is bundled into the FMUs: keep it free of imports beyond the standard library.
"""
__version__ = "0.1.0"
