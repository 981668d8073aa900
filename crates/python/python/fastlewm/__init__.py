"""fastlewm: Fast LeWorldModel in Rust, from Python.

- :class:`WorldModel`: a run trained by ``fastlewm train`` or imported from LeWM / the
  released Fast-LeWM; ``encode``, ``predict``, ``plan``, and ``get_cost`` for
  stable-worldmodel's solvers.
- :class:`CEMSolver`: stable-worldmodel's solver protocol with the CEM loop in Rust;
  :class:`ICEMSolver` and :class:`MPPISolver` the same over iCEM and MPPI.
- :class:`FastlewmEnv`: the four environments as gymnasium envs (``fastlewm/TwoRoom-v0``,
  ``fastlewm/PushT-v0``, ``fastlewm/Reacher-v0``, ``fastlewm/Cube-v0``, registered on import).
- :class:`Dataset`: dataset directories with memory-mapped columns and clip sampling.

Errors from the Rust core keep their one-line messages: ``FileNotFoundError`` for a missing
file, ``ValueError`` for bad shapes, dtypes and settings, :class:`FastlewmError` otherwise.
See docs/python.md.
"""

from ._fastlewm import FastlewmError, __version__, env_names, kernels
from .dataset import Dataset
from .envs import ENV_IDS, FastlewmEnv, register
from .model import WorldModel
from .solver import CEMSolver, ICEMSolver, MPPISolver

register()

__all__ = [
    "CEMSolver",
    "Dataset",
    "ENV_IDS",
    "FastlewmEnv",
    "FastlewmError",
    "ICEMSolver",
    "MPPISolver",
    "WorldModel",
    "__version__",
    "env_names",
    "kernels",
]
