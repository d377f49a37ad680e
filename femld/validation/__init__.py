"""Independent cross-checks of femld against other finite element codes (optional extra
``femld[validation]``).  :mod:`femld.validation.opensees` imports ``openseespy`` only when a
check runs."""

from .opensees import OpenSeesResult, femld_shear, opensees_shear, require_opensees

__all__ = ["OpenSeesResult", "opensees_shear", "femld_shear", "require_opensees"]
