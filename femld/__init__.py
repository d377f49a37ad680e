"""femld: finite element - Langevin dynamics of thermally fluctuating filaments and networks.

Declare a :class:`Scene`, ``compile`` it to a :class:`Model`, pick an integrator and run a
:class:`Simulation`::

    import femld
    scene = femld.Scene.from_yaml("examples/fig3_single_filament.yaml")
    result = femld.run_scene(scene)
    print(result.summary["observables"]["midpoint_w2"])
"""

from . import (
    registry,  # noqa: E402
    sweep,  # noqa: E402  (callable module: femld.sweep(...) runs a sweep)
)
from ._version import __version__
from .api import build_integrator, run_scene, solve_scene  # noqa: E402
from .errors import ModelError, SceneError  # noqa: E402
from .model import Model  # noqa: E402
from .scene import (  # noqa: E402
    Clamp,
    DistributedLoad,
    Filament,
    Hinge,
    IntegratorSpec,
    Material,
    ModelSpec,
    ObservableSpec,
    PointLoad,
    Prescribed,
    RunSpec,
    Scene,
    ThermalBath,
)
from .simulation import NonFiniteError, Result, Simulation  # noqa: E402

__all__ = [
    "__version__",
    "registry",
    "Scene",
    "ModelSpec",
    "Filament",
    "Material",
    "Hinge",
    "Clamp",
    "Prescribed",
    "DistributedLoad",
    "PointLoad",
    "ThermalBath",
    "IntegratorSpec",
    "RunSpec",
    "ObservableSpec",
    "SceneError",
    "Model",
    "ModelError",
    "Simulation",
    "Result",
    "NonFiniteError",
    "build_integrator",
    "run_scene",
    "solve_scene",
    "sweep",
]
