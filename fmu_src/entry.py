"""pythonfmu's entry point of a hydrocosim FMU, the same file in every FMU: the build copies it as
<identifier>_entry.py beside <identifier>_entry.txt, which names the model and its size. pythonfmu runs it anew
at every fmi2Instantiate and takes the Fmi2Slave class it finds here; that class is made once per process
(hydrocosim_fmu_common.entry_class), so an instantiate/free cycle leaves no class behind, and its instances
are the model's."""
import hydrocosim_fmu_common

# pythonfmu's findClass releases a reference to this module's namespace it never took, once per run of this
# script: the reference it will release is taken here
hydrocosim_fmu_common.hold(globals())
HydrocosimFMU = hydrocosim_fmu_common.entry_class(__name__)
