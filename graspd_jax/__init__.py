"""graspd_jax: differentiable contact-rich grasp synthesis for multi-fingered hands.

    import jax, graspd_jax as gj
    hand = gj.load_hand()                        # the bundled Shadow Hand
    obj = gj.load_object("mug.obj", scale=1.0)   # metres
    grasps = gj.optimize(hand, obj, key=jax.random.key(0), num_grasps=64, config=gj.Config())
    best = gj.screen(hand, obj, grasps, 16)      # the 16 whose closing holds the object best
    metrics = gj.evaluate(hand, obj, best)

Everything else lives in submodules (`graspd_jax.losses`, `graspd_jax.objectives`,
`graspd_jax.optim`, ...).
"""

from graspd_jax import _quiet

_quiet.import_mjx()  # before anything imports mujoco.mjx: no "Failed to import warp" lines

from graspd_jax.config import Config  # noqa: E402
from graspd_jax.evaluate import EvalConfig, Metrics, evaluate, screen  # noqa: E402
from graspd_jax.hand import Hand, load_hand  # noqa: E402
from graspd_jax.objects import GraspObject, MeshError, load_object  # noqa: E402
from graspd_jax.optim.optimizer import Grasps, optimize  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Config",
    "EvalConfig",
    "GraspObject",
    "Grasps",
    "Hand",
    "MeshError",
    "Metrics",
    "evaluate",
    "load_hand",
    "load_object",
    "optimize",
    "screen",
]
