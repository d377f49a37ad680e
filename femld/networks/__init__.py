"""Network generators: random Mikado networks and triangular lattices as ordinary model specs.

Every generator returns a :class:`~femld.scene.ModelSpec` of filaments and rigid crosslinks (no
supports, no bath unless given), so a network can be saved as YAML, edited and run like any
scene::

    from femld import Scene
    from femld.networks import mikado, network_stats

    spec = mikado(90, box=(3, 3), seed=1)
    print(network_stats(spec))
    Scene(model=spec).to_yaml()

Simple shear (``model.shear``) and strain sweeps live in :mod:`femld.networks.shear`; the source
paper's network and run settings in :mod:`femld.networks.paper`.
"""

from .closed import closed_filament, closed_filament_states, stored_fraction
from .draw import draw_network, draw_network_3d, node_layout
from .lattice import triangular_lattice, triangular_lattice_modulus
from .mikado import NetworkStats, from_lines, mikado, network_stats
from .paper import paper_network, paper_scene
from .random3d import (
    Generation3D,
    NetworkStats3D,
    from_lines_3d,
    network_stats_3d,
    random_network_3d,
)
from .shear import (
    ShearTable,
    athermal_response,
    linear_modulus,
    regime_transitions,
    sheared,
    strain_sweep,
)

__all__ = [
    "closed_filament",
    "closed_filament_states",
    "stored_fraction",
    "mikado",
    "from_lines",
    "triangular_lattice",
    "triangular_lattice_modulus",
    "network_stats",
    "NetworkStats",
    "draw_network",
    "node_layout",
    "paper_network",
    "paper_scene",
    "sheared",
    "linear_modulus",
    "athermal_response",
    "strain_sweep",
    "regime_transitions",
    "ShearTable",
    "random_network_3d",
    "from_lines_3d",
    "Generation3D",
    "network_stats_3d",
    "NetworkStats3D",
    "draw_network_3d",
]
