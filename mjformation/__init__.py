"""mjformation: decentralized MPC of a multirotor formation, simulated in MuJoCo.

Frames: world frame is z-up (ENU), metres, seconds, newtons. Quaternions are (w, x, y, z),
MuJoCo's order.
"""

import os

# Headless by default: MuJoCo picks its GL backend when first imported. Override by setting
# MUJOCO_GL (e.g. "osmesa" or "glfw") before importing mjformation.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# One BLAS thread unless the user chose: the MPC's algebra is on 15-variable dense QPs, where
# threads only add overhead (15-50 ms instead of microseconds on a loaded 2-core machine) and
# may reorder sums between runs. Takes effect when mjformation is imported before numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"

# Gymnasium registration (after MUJOCO_GL above: the environment renders through MuJoCo).
# The episode length comes from the scenario's duration inside the environment.
from gymnasium.envs.registration import register, registry

if "mjformation/Formation-v0" not in registry:
    register(id="mjformation/Formation-v0", entry_point="mjformation.env:FormationEnv")
