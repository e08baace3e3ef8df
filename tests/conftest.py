"""Import mjformation first so MUJOCO_GL=egl is set before any test module imports mujoco."""

import mjformation  # noqa: F401
