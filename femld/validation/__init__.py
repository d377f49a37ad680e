"""Independent cross-checks of femld against other finite element codes (optional extra
``femld[validation]``).  :mod:`femld.validation.opensees` imports ``openseespy`` only when a
check runs; :mod:`femld.validation.make_reference` writes the committed OpenSees reference that
the tests compare against where openseespy cannot load."""

from .opensees import (
    OpenSeesResult,
    OpenSeesUnavailable,
    femld_shear,
    opensees_shear,
    opensees_unavailable,
    openseespy_installed,
    require_opensees,
)

__all__ = [
    "OpenSeesResult",
    "OpenSeesUnavailable",
    "opensees_shear",
    "femld_shear",
    "require_opensees",
    "opensees_unavailable",
    "openseespy_installed",
]
