"""pythonfmu's entry point of a hydrocosim FMU, the same file in every FMU: the build copies it as
<identifier>_entry.py beside <identifier>_entry.txt, which names the model and its size. pythonfmu runs it anew
at every fmi2Instantiate and finds the class below by its `class ...(Fmi2Slave):` line; the class only hands
over to the model's, made once per process."""
from pathlib import Path

from pythonfmu import Fmi2Slave

from hydrocosim_fmu_common import entry_instance


class HydrocosimFMU(Fmi2Slave):
    do_step = None  # not abstract; __new__ returns the model's instance

    def __new__(cls, **kwargs):
        return entry_instance(Path(__file__).stem, kwargs)
