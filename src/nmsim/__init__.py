"""nmsim: closed-loop neuromusculoskeletal simulation.

Implements Rengifo, Aoustin, Plestan & Chevallereau (2010), J. Biomech. Eng.
132(4): Hill-type musculotendon units, the instantaneous force envelope, a
two-joint six-muscle arm, and a cascade controller with a per-step force-sharing
quadratic program.
"""

__version__ = "0.1.0"

from nmsim import _jit_cache  # noqa: E402

_jit_cache.configure()  # before any compiled module is imported

from nmsim.errors import ModelFileError, NmsimError  # noqa: E402
from nmsim.models import Model, load_model  # noqa: E402
from nmsim.simulation.api import simulate  # noqa: E402
from nmsim.simulation.batch import simulate_batch  # noqa: E402

__all__ = ["Model", "ModelFileError", "NmsimError", "load_model", "simulate", "simulate_batch", "__version__"]
